//! Uniform bucket grid over the master vertices for the closest-master-node search (built once:
//! the master is rigid). Cells are cubes of side h over the vertices' bounding box, h chosen so
//! that there are about as many cells as vertices (at least the mean edge length); cell →
//! vertices in CSR form, vertices in increasing index order.
//!
//! Query: the cell of the point (clamped into the grid), then shells of cells at Chebyshev
//! distance r = 0, 1, 2, ... around it; after shell r, every unvisited vertex lies beyond one of
//! the faces of the visited block that is not on the grid boundary, so the search stops when the
//! best distance is at most the distance from the point to the nearest such face. Exact (the
//! same vertex as a brute-force search; ties go to the lower index) and allocation-free.

#[derive(Debug, Clone)]
pub struct BucketGrid {
    origin: [f64; 3],
    h: f64,
    inv_h: f64,
    dims: [usize; 3],
    offsets: Vec<u32>,
    items: Vec<u32>,
    points: Vec<[f64; 3]>,
}

impl BucketGrid {
    pub fn new(points: &[[f64; 3]], min_cell: f64) -> Self {
        let (lo, hi) = crate::mesh::bounds(points);
        let ext: [f64; 3] = std::array::from_fn(|d| (hi[d] - lo[d]).max(0.0));
        let diag = (ext[0] * ext[0] + ext[1] * ext[1] + ext[2] * ext[2]).sqrt().max(1e-300);
        // Volume of the box with each side at least 1 % of the diagonal (flat point sets).
        let vol: f64 = ext.iter().map(|e| e.max(0.01 * diag)).product();
        let mut h = (vol / points.len().max(1) as f64).cbrt().max(min_cell).max(1e-9 * diag);
        // At most 2^21 cells per axis and 2^24 in all.
        loop {
            let dims: [usize; 3] = std::array::from_fn(|d| ((ext[d] / h).floor() as usize + 1).min(1 << 21));
            if dims.iter().product::<usize>() <= 1 << 24 {
                break;
            }
            h *= 1.5;
        }
        let dims: [usize; 3] = std::array::from_fn(|d| (ext[d] / h).floor() as usize + 1);
        let ncell = dims[0] * dims[1] * dims[2];
        let mut g = BucketGrid {
            origin: lo,
            h,
            inv_h: 1.0 / h,
            dims,
            offsets: vec![0; ncell + 1],
            items: vec![0; points.len()],
            points: points.to_vec(),
        };
        let cells: Vec<usize> = points.iter().map(|p| g.cell_index(g.cell_of(*p))).collect();
        for &c in &cells {
            g.offsets[c + 1] += 1;
        }
        for c in 0..ncell {
            g.offsets[c + 1] += g.offsets[c];
        }
        let mut fill = g.offsets.clone();
        for (i, &c) in cells.iter().enumerate() {
            g.items[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        g
    }

    #[inline]
    fn cell_of(&self, p: [f64; 3]) -> [usize; 3] {
        std::array::from_fn(|d| {
            let c = ((p[d] - self.origin[d]) * self.inv_h).floor();
            if c <= 0.0 || c.is_nan() {
                0
            } else {
                (c as usize).min(self.dims[d] - 1)
            }
        })
    }

    #[inline]
    fn cell_index(&self, c: [usize; 3]) -> usize {
        c[0] + self.dims[0] * (c[1] + self.dims[1] * c[2])
    }

    #[inline]
    fn scan(&self, cell: usize, p: [f64; 3], best: &mut (u32, f64)) {
        for &v in &self.items[self.offsets[cell] as usize..self.offsets[cell + 1] as usize] {
            let q = self.points[v as usize];
            let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2);
            if d2 < best.1 || (d2 == best.1 && v < best.0) {
                *best = (v, d2);
            }
        }
    }

    /// Index of the closest point and the squared distance to it.
    pub fn nearest(&self, p: [f64; 3]) -> (usize, f64) {
        let c = self.cell_of(p);
        let mut best = (u32::MAX, f64::INFINITY);
        let max_r = self.dims.iter().copied().max().unwrap_or(1);
        for r in 0..=max_r {
            let lo: [usize; 3] = std::array::from_fn(|d| c[d].saturating_sub(r));
            let hi: [usize; 3] = std::array::from_fn(|d| (c[d] + r).min(self.dims[d] - 1));
            // Shell r: the cells of the block [lo, hi] with Chebyshev distance exactly r.
            for k in lo[2]..=hi[2] {
                let kz = k.abs_diff(c[2]) == r;
                for j in lo[1]..=hi[1] {
                    let jy = j.abs_diff(c[1]) == r;
                    if kz || jy {
                        for i in lo[0]..=hi[0] {
                            self.scan(self.cell_index([i, j, k]), p, &mut best);
                        }
                    } else {
                        // Only the two x ends of the row are in the shell.
                        if c[0] >= r {
                            self.scan(self.cell_index([c[0] - r, j, k]), p, &mut best);
                        }
                        if r > 0 && c[0] + r < self.dims[0] {
                            self.scan(self.cell_index([c[0] + r, j, k]), p, &mut best);
                        }
                    }
                }
            }
            // Distance to the nearest open face of the visited block.
            let mut bound = f64::INFINITY;
            for d in 0..3 {
                if lo[d] > 0 {
                    let face = self.origin[d] + lo[d] as f64 * self.h;
                    bound = bound.min((p[d] - face).max(0.0));
                }
                if hi[d] + 1 < self.dims[d] {
                    let face = self.origin[d] + (hi[d] + 1) as f64 * self.h;
                    bound = bound.min((face - p[d]).max(0.0));
                }
            }
            if bound == f64::INFINITY || best.1 <= bound * bound {
                break;
            }
        }
        (best.0 as usize, best.1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(points: &[[f64; 3]], p: [f64; 3]) -> (usize, f64) {
        let mut best = (usize::MAX, f64::INFINITY);
        for (i, q) in points.iter().enumerate() {
            let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2);
            if d2 < best.1 {
                best = (i, d2);
            }
        }
        best
    }

    /// xorshift64*: deterministic pseudo-random numbers in [0, 1).
    pub(crate) struct Rng(pub u64);
    impl Rng {
        pub fn next(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            (self.0.wrapping_mul(0x2545F4914F6CDD1D) >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    #[test]
    fn nearest_equals_brute_force_on_random_clouds() {
        let mut rng = Rng(0x9E3779B97F4A7C15);
        for (n, flat) in [(1usize, false), (7, false), (500, false), (3000, true), (2000, false)] {
            let pts: Vec<[f64; 3]> = (0..n)
                .map(|_| {
                    let z = if flat { 0.0 } else { rng.next() * 0.5 };
                    [rng.next() * 2.0 - 1.0, rng.next(), z]
                })
                .collect();
            let g = BucketGrid::new(&pts, 0.0);
            for _ in 0..2000 {
                // Query points inside and well outside the cloud's box.
                let p = [rng.next() * 6.0 - 3.0, rng.next() * 3.0 - 1.0, rng.next() * 3.0 - 1.5];
                assert_eq!(g.nearest(p), brute(&pts, p), "n = {n}, p = {p:?}");
            }
        }
    }
}
