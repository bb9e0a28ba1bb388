//! Small geometric kernels of the contact search: closest point on a triangle (with the Voronoi
//! region it lies in) and the exact distance from a point to an ellipsoid.

/// Which part of a triangle the closest point lies on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Feature {
    /// The interior of the face.
    Face,
    /// Local edge k: from vertex k to vertex (k + 1) mod 3.
    Edge(u8),
    /// Local vertex k.
    Vertex(u8),
}

#[inline]
pub fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
pub fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline]
pub fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}
#[inline]
pub fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline]
pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
#[inline]
pub fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}
#[inline]
pub fn dist2(a: [f64; 3], b: [f64; 3]) -> f64 {
    let d = sub(a, b);
    dot(d, d)
}

/// Closest point to `p` on the triangle (a, b, c) and its region (Ericson, Real-Time Collision
/// Detection, §5.1.5: the Voronoi regions of the vertices, then of the edges, else the face).
#[inline]
pub fn closest_point_triangle(p: [f64; 3], a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> ([f64; 3], Feature) {
    let ab = sub(b, a);
    let ac = sub(c, a);
    let ap = sub(p, a);
    let d1 = dot(ab, ap);
    let d2 = dot(ac, ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return (a, Feature::Vertex(0));
    }
    let bp = sub(p, b);
    let d3 = dot(ab, bp);
    let d4 = dot(ac, bp);
    if d3 >= 0.0 && d4 <= d3 {
        return (b, Feature::Vertex(1));
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (add(a, scale(ab, v)), Feature::Edge(0));
    }
    let cp = sub(p, c);
    let d5 = dot(ab, cp);
    let d6 = dot(ac, cp);
    if d6 >= 0.0 && d5 <= d6 {
        return (c, Feature::Vertex(2));
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (add(a, scale(ac, w)), Feature::Edge(2));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (add(b, scale(sub(c, b), w)), Feature::Edge(1));
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    (add(a, add(scale(ab, v), scale(ac, w))), Feature::Face)
}

/// Closest point on the ellipsoid Σ (x_i/a_i)² = 1 (centred at the origin) to `p`, and the
/// signed distance (positive outside). The closest point is x_i = a_i² p_i / (a_i² + t) with t
/// the root of Σ (a_i p_i / (a_i² + t))² = 1 on (−min a_i², ∞) (the function decreases there);
/// safeguarded Newton on a bracket, to round-off. For the chord-error figure of a generated
/// skull and for tests; not on the hot path.
pub fn ellipsoid_closest_point(p: [f64; 3], a: [f64; 3]) -> ([f64; 3], f64) {
    let a2 = [a[0] * a[0], a[1] * a[1], a[2] * a[2]];
    let r = (0..3).map(|d| (p[d] / a[d]).powi(2)).sum::<f64>();
    let f = |t: f64| -> (f64, f64) {
        let mut v = -1.0;
        let mut dv = 0.0;
        for d in 0..3 {
            let q = a[d] * p[d] / (a2[d] + t);
            v += q * q;
            dv += -2.0 * q * q / (a2[d] + t);
        }
        (v, dv)
    };
    let amin2 = a2[0].min(a2[1]).min(a2[2]);
    let amax = a[0].max(a[1]).max(a[2]);
    let pn = norm(p);
    // Bracket: f(lo) > 0 > f(hi).
    let mut lo = -amin2;
    let mut hi = (amax * pn).max(amax * amax);
    while f(hi).0 > 0.0 {
        hi *= 2.0;
    }
    // t = 0 is the root for a point on the surface: Newton from there converges in a few
    // iterations for the points near it that matter here.
    let mut t = 0.0f64;
    for _ in 0..200 {
        let (v, dv) = f(t);
        if v > 0.0 {
            lo = lo.max(t);
        } else {
            hi = hi.min(t);
        }
        let mut tn = t - v / dv;
        if !(tn > lo && tn < hi && tn.is_finite()) {
            tn = 0.5 * (lo + hi);
        }
        if (tn - t).abs() <= 1e-15 * (amin2 + t.abs()) {
            t = tn;
            break;
        }
        t = tn;
    }
    let x: [f64; 3] = std::array::from_fn(|d| a2[d] * p[d] / (a2[d] + t));
    let dist = norm(sub(p, x));
    (x, if r >= 1.0 { dist } else { -dist })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triangle_regions() {
        let (a, b, c) = ([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
        let t = |p| closest_point_triangle(p, a, b, c);
        let (q, f) = t([0.2, 0.3, 0.7]);
        assert!(f == Feature::Face && dist2(q, [0.2, 0.3, 0.0]) < 1e-30, "{q:?}");
        assert_eq!(t([-1.0, -1.0, 0.5]), (a, Feature::Vertex(0)));
        assert_eq!(t([2.0, -0.5, 0.0]), (b, Feature::Vertex(1)));
        assert_eq!(t([-0.1, 3.0, 1.0]), (c, Feature::Vertex(2)));
        assert_eq!(t([0.5, -2.0, 1.0]), ([0.5, 0.0, 0.0], Feature::Edge(0)));
        assert_eq!(t([-2.0, 0.25, -1.0]), ([0.0, 0.25, 0.0], Feature::Edge(2)));
        let (q, f) = t([1.0, 1.0, 0.3]);
        assert_eq!(f, Feature::Edge(1));
        assert!(dist2(q, [0.5, 0.5, 0.0]) < 1e-30);
    }

    #[test]
    fn ellipsoid_distance_sphere_and_axes() {
        let (x, d) = ellipsoid_closest_point([0.0, 0.0, 3.0], [1.0, 1.0, 1.0]);
        assert!((d - 2.0).abs() < 1e-14 && dist2(x, [0.0, 0.0, 1.0]) < 1e-28);
        let (x, d) = ellipsoid_closest_point([0.1, 0.2, 0.2], [2.0, 2.0, 2.0]);
        assert!((d + (2.0 - 0.3)).abs() < 1e-13, "{d}");
        assert!((norm(x) - 2.0).abs() < 1e-13);
        // On an axis of an ellipsoid, outside: the closest point is the axis end.
        let (x, d) = ellipsoid_closest_point([0.0, 0.5, 0.0], [0.08, 0.065, 0.065]);
        assert!((d - 0.435).abs() < 1e-13 && (x[1] - 0.065).abs() < 1e-15);
        // Optimality: p − x is normal to the surface at x (parallel to the gradient).
        let a = [0.08, 0.065, 0.05];
        for p in [[0.07, 0.03, 0.02], [0.01, -0.06, 0.049], [0.09, 0.05, -0.03]] {
            let (x, _) = ellipsoid_closest_point(p, a);
            let g = [x[0] / (a[0] * a[0]), x[1] / (a[1] * a[1]), x[2] / (a[2] * a[2])];
            let r = sub(p, x);
            assert!(norm(cross(g, r)) <= 1e-9 * norm(g) * norm(r).max(1e-12), "{p:?}");
            let on = (0..3).map(|d| (x[d] / a[d]).powi(2)).sum::<f64>();
            assert!((on - 1.0).abs() < 1e-12);
        }
    }
}
