//! Small dense maths aliases (nalgebra).

pub type Real = f64;
pub type Vec3 = nalgebra::Vector3<f64>;
pub type Mat3 = nalgebra::Matrix3<f64>;

/// Eight values, one per point of a group computed at once (hex8_full's Gauss points, or the
/// elements of a group of the tet4 kernels and of hex8_ui's AVX2 kernel): each operation on them
/// is two 4-wide vector operations.
pub type Lanes = [f64; 8];

/// A 3×3 matrix at 8 points, point-minor: `m[i][j][g]`.
pub type Mat3Lanes = [[Lanes; 3]; 3];

/// Point g of a point-minor matrix.
#[inline(always)]
pub fn lane(m: &Mat3Lanes, g: usize) -> Mat3 {
    Mat3::new(
        m[0][0][g], m[0][1][g], m[0][2][g], m[1][0][g], m[1][1][g], m[1][2][g], m[2][0][g], m[2][1][g], m[2][2][g],
    )
}

/// cof(F) at the 8 points: cof_ij = F_(i+1)(j+1) F_(i+2)(j+2) − F_(i+1)(j+2) F_(i+2)(j+1) (the
/// same products and differences as [`crate::material::cofactor`], so each lane is bit-identical
/// to it).
#[inline(always)]
pub fn cofactor_lanes(f: &Mat3Lanes) -> Mat3Lanes {
    let mut c = [[[0.0; 8]; 3]; 3];
    for i in 0..3 {
        let (i1, i2) = ((i + 1) % 3, (i + 2) % 3);
        for j in 0..3 {
            let (j1, j2) = ((j + 1) % 3, (j + 2) % 3);
            for g in 0..8 {
                c[i][j][g] = f[i1][j1][g] * f[i2][j2][g] - f[i1][j2][g] * f[i2][j1][g];
            }
        }
    }
    c
}

/// J = det F at the 8 points, as row 0 of F · row 0 of cof(F) ([`crate::material::det_from_cofactor`]
/// per lane).
#[inline(always)]
pub fn det_lanes(f: &Mat3Lanes, cof: &Mat3Lanes) -> Lanes {
    let mut j = [0.0; 8];
    for g in 0..8 {
        j[g] = f[0][0][g] * cof[0][0][g] + f[0][1][g] * cof[0][1][g] + f[0][2][g] * cof[0][2][g];
    }
    j
}

/// The identity at every point.
pub const IDENTITY_LANES: Mat3Lanes = {
    let mut m = [[[0.0; 8]; 3]; 3];
    let mut i = 0;
    while i < 3 {
        m[i][i] = [1.0; 8];
        i += 1;
    }
    m
};

/// Set point g of a point-minor matrix.
#[inline(always)]
pub fn set_lane(m: &mut Mat3Lanes, g: usize, v: &Mat3) {
    for i in 0..3 {
        for j in 0..3 {
            m[i][j][g] = v[(i, j)];
        }
    }
}
