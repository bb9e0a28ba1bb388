//! Element inversion where it happens first: at the corners of a hex8.
//!
//! The trilinear map's Jacobian det(∂x/∂ξ) varies over the element, and a hex folds at a
//! corner (a node pushed across the opposite face) well before any integration point sees
//! J ≤ 0: on a compressed near-incompressible cube, 8 of 64 elements had a negative corner
//! Jacobian while every Gauss-point J stayed ≥ 0.32. The check here takes only the reference
//! coordinates, the displacements and the connectivity, so it serves every hex formulation.
//! J at a corner is det(∂x/∂ξ) / det(∂X/∂ξ) there (det F of the map at that corner).

use crate::math::Mat3;
use crate::mesh::HEX8_NATURAL;
use rayon::prelude::*;

/// ∂h_b/∂ξ_k at the corner ξ = HEX8_NATURAL[a]: CORNER_DXI[a][b][k].
const CORNER_DXI: [[[f64; 3]; 8]; 8] = {
    let mut d = [[[0.0; 3]; 8]; 8];
    let mut a = 0;
    while a < 8 {
        let p = HEX8_NATURAL[a];
        let mut b = 0;
        while b < 8 {
            let n = HEX8_NATURAL[b];
            let (sx, sy, sz) = (1.0 + n[0] * p[0], 1.0 + n[1] * p[1], 1.0 + n[2] * p[2]);
            d[a][b] = [n[0] * sy * sz / 8.0, sx * n[1] * sz / 8.0, sx * sy * n[2] / 8.0];
            b += 1;
        }
        a += 1;
    }
    d
};

/// Elements per parallel task.
const CHUNK: usize = 1024;

/// Smallest corner Jacobian of one hex8 (`x` reference coordinates, `u` displacements of its
/// nodes). Non-finite if a displacement is.
pub fn hex8_min_corner_jacobian(x: &[[f64; 3]; 8], u: &[[f64; 3]; 8]) -> f64 {
    let mut min_j = f64::INFINITY;
    for dxi in &CORNER_DXI {
        let j0 = Mat3::from_fn(|i, k| (0..8).map(|b| x[b][i] * dxi[b][k]).sum());
        let j = Mat3::from_fn(|i, k| (0..8).map(|b| (x[b][i] + u[b][i]) * dxi[b][k]).sum());
        let r = j.determinant() / j0.determinant();
        // NaN propagates (min would drop it).
        if !(r >= min_j) {
            min_j = r;
        }
    }
    min_j
}

/// The smallest corner Jacobian over the hexes `conn` (node indices into `nodes` and `u`) and
/// the position in `conn` of the element that has it (the lowest position among equals, so the
/// answer is independent of the thread count). (∞, usize::MAX) for no elements.
pub fn hex8_min_corner_jacobian_of(nodes: &[[f64; 3]], u: &[[f64; 3]], conn: &[[u32; 8]]) -> (f64, usize) {
    let chunk_min = |ci: usize, cells: &[[u32; 8]]| -> (f64, usize) {
        let mut best = (f64::INFINITY, usize::MAX);
        for (k, c) in cells.iter().enumerate() {
            let x = c.map(|n| nodes[n as usize]);
            let d = c.map(|n| u[n as usize]);
            let j = hex8_min_corner_jacobian(&x, &d);
            // A smaller J, or the first NaN (kept: a NaN is never replaced).
            if !(j >= best.0) && !best.0.is_nan() {
                best = (j, ci * CHUNK + k);
            }
        }
        best
    };
    let merge = |a: (f64, usize), b: (f64, usize)| -> (f64, usize) {
        // NaN first, then the smaller J, then the lower index.
        let key = |p: (f64, usize)| (!p.0.is_nan(), p.0, p.1);
        let (ka, kb) = (key(a), key(b));
        if (ka.0, ka.1) < (kb.0, kb.1) || ((ka.0, ka.1) == (kb.0, kb.1) && ka.2 <= kb.2) {
            a
        } else {
            b
        }
    };
    if conn.len() <= CHUNK || rayon::current_num_threads() == 1 {
        conn.chunks(CHUNK).enumerate().map(|(ci, c)| chunk_min(ci, c)).fold((f64::INFINITY, usize::MAX), merge)
    } else {
        conn.par_chunks(CHUNK)
            .enumerate()
            .map(|(ci, c)| chunk_min(ci, c))
            .collect::<Vec<_>>()
            .into_iter()
            .fold((f64::INFINITY, usize::MAX), merge)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_cube() -> [[f64; 3]; 8] {
        HEX8_NATURAL.map(|n| [0.5 * (n[0] + 1.0), 0.5 * (n[1] + 1.0), 0.5 * (n[2] + 1.0)])
    }

    #[test]
    fn homogeneous_deformation_gives_det_f_at_every_corner() {
        let x = unit_cube();
        let f = [[0.7, 0.1, 0.0], [0.0, 1.3, 0.2], [0.05, 0.0, 0.9]];
        let det = Mat3::from_fn(|i, j| f[i][j]).determinant();
        let u = x.map(|p| std::array::from_fn(|i| (0..3).map(|j| f[i][j] * p[j]).sum::<f64>() - p[i]));
        assert!((hex8_min_corner_jacobian(&x, &u) - det).abs() < 1e-12 * det);
    }

    #[test]
    fn a_node_pushed_across_the_opposite_face_inverts_its_corner_but_not_the_centre() {
        let x = unit_cube();
        let mut u = [[0.0; 3]; 8];
        // node 6 (1, 1, 1) pushed down through the bottom face z = 0
        u[6] = [0.0, 0.0, -1.3];
        assert!(hex8_min_corner_jacobian(&x, &u) < 0.0);
        // the volume (the centre's J) is still positive
        let centre =
            Mat3::from_fn(|i, k| (0..8).map(|b| (x[b][i] + u[b][i]) * HEX8_NATURAL[b][k] / 8.0).sum::<f64>() * 2.0);
        assert!(centre.determinant() > 0.0);
        let nodes: Vec<[f64; 3]> = x.to_vec();
        let (j, e) = hex8_min_corner_jacobian_of(&nodes, &u, &[[0, 1, 2, 3, 4, 5, 6, 7]]);
        assert!(j < 0.0 && e == 0);
    }
}
