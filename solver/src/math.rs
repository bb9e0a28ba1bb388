//! Small dense maths aliases (nalgebra).

pub type Real = f64;
pub type Vec3 = nalgebra::Vector3<f64>;
pub type Mat3 = nalgebra::Matrix3<f64>;

/// Eight values, one per point of a group computed at once (hex8_full's Gauss points): each
/// operation on them is two 4-wide vector operations.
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

/// Set point g of a point-minor matrix.
#[inline(always)]
pub fn set_lane(m: &mut Mat3Lanes, g: usize, v: &Mat3) {
    for i in 0..3 {
        for j in 0..3 {
            m[i][j][g] = v[(i, j)];
        }
    }
}
