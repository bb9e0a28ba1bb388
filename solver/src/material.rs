//! Hyperelastic materials in Total Lagrangian form.
//!
//! Each material gives the strain energy density Ψ (per unit reference volume), the first
//! Piola–Kirchhoff stress P = ∂Ψ/∂F (what the element kernels use: f_a = V0 P ∂h_a/∂X, which is
//! the same as V0 F S ∂h_a/∂X of docs/algorithms.md §1 without forming S), and the second
//! Piola–Kirchhoff stress S = F⁻¹P = ∂Ψ/∂E. All are tested against finite differences of Ψ.

use crate::math::{lane, set_lane, Lanes, Mat3, Mat3Lanes};

/// Elastic constants shared by all isotropic materials, from (E, ν).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Elastic {
    pub youngs_modulus: f64,
    pub poisson_ratio: f64,
    pub density: f64,
}

impl Elastic {
    /// Shear modulus μ = E / (2(1+ν)).
    pub fn mu(&self) -> f64 {
        self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))
    }
    /// Bulk modulus κ = E / (3(1−2ν)).
    pub fn kappa(&self) -> f64 {
        self.youngs_modulus / (3.0 * (1.0 - 2.0 * self.poisson_ratio))
    }
    /// Lamé λ = Eν / ((1+ν)(1−2ν)).
    pub fn lambda(&self) -> f64 {
        let (e, nu) = (self.youngs_modulus, self.poisson_ratio);
        e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    }
    /// P-wave modulus λ + 2μ (= κ + 4μ/3).
    pub fn p_modulus(&self) -> f64 {
        self.lambda() + 2.0 * self.mu()
    }
    /// Dilatational wave speed c = sqrt(E(1−ν) / (ρ(1+ν)(1−2ν))) (docs/algorithms.md §2).
    pub fn wave_speed(&self) -> f64 {
        (self.p_modulus() / self.density).sqrt()
    }
}

/// A hyperelastic material law. Implementations are small `Copy` structs so that the element
/// kernels are monomorphised per material (one dispatch per block, never per element).
pub trait Material: Copy + Send + Sync + 'static {
    /// Strain energy density Ψ(F) per unit reference volume.
    fn energy(&self, f: &Mat3) -> f64;
    /// First Piola–Kirchhoff stress P = ∂Ψ/∂F.
    fn pk1(&self, f: &Mat3) -> Mat3;
    /// P and J = det F together (kernels need both): J from the cofactor ([`det_from_cofactor`]),
    /// P from [`Material::pk1_with_cofactor`]. This is each lane of [`Material::pk1_lanes`] with
    /// `cofactor_lanes` and `det_lanes`, so the one-element and the grouped kernels agree bit for bit.
    #[inline(always)]
    fn pk1_and_j(&self, f: &Mat3) -> (Mat3, f64) {
        let cof = cofactor(f);
        let j = det_from_cofactor(f, &cof);
        (self.pk1_with_cofactor(f, &cof, j), j)
    }
    /// P, given cof(F) and J = det F that the kernel has already formed (a material whose stress
    /// is written with the cofactor overrides this to reuse them).
    #[inline(always)]
    fn pk1_with_cofactor(&self, f: &Mat3, _cof: &Mat3, _j: f64) -> Mat3 {
        self.pk1(f)
    }
    /// P at 8 points at once from point-minor F, cof(F) and J (`f[i][j][g]`: hex8_full's Gauss
    /// points). The default goes point by point; a material overrides it with lane arithmetic.
    #[inline(always)]
    fn pk1_lanes(&self, f: &Mat3Lanes, cof: &Mat3Lanes, j: &Lanes) -> Mat3Lanes {
        let mut p = [[[0.0; 8]; 3]; 3];
        for g in 0..8 {
            set_lane(&mut p, g, &self.pk1_with_cofactor(&lane(f, g), &lane(cof, g), j[g]));
        }
        p
    }
    /// The first elasticity tensor A = ∂P/∂F at F, `a[3i + J][3j + L]` = ∂P_iJ/∂F_jL. The default
    /// is central differences of [`Material::pk1`], symmetrised (A is symmetric for a
    /// hyperelastic law); a material overrides it with its closed form.
    fn tangent(&self, f: &Mat3) -> [[f64; 9]; 9] {
        const H: f64 = 1e-6;
        let mut a = [[0.0; 9]; 9];
        for s in 0..9 {
            let (mut fp, mut fm) = (*f, *f);
            fp[(s / 3, s % 3)] += H;
            fm[(s / 3, s % 3)] -= H;
            let dp = (self.pk1(&fp) - self.pk1(&fm)) / (2.0 * H);
            for (r, row) in a.iter_mut().enumerate() {
                row[s] = dp[(r / 3, r % 3)];
            }
        }
        for r in 0..9 {
            for s in r + 1..9 {
                let m = 0.5 * (a[r][s] + a[s][r]);
                a[r][s] = m;
                a[s][r] = m;
            }
        }
        a
    }
    /// Second Piola–Kirchhoff stress S = F⁻¹ P (= ∂Ψ/∂E).
    fn pk2(&self, f: &Mat3) -> Mat3 {
        f.try_inverse().map(|fi| fi * self.pk1(f)).unwrap_or(Mat3::from_element(f64::NAN))
    }
    /// Pressure-like volumetric response for averaged-pressure elements: p(J) = U'(J).
    fn pressure(&self, j: f64) -> f64;
    /// p'(J) = U''(J) (the element tangents of the averaged-volume formulations). The default is
    /// a central difference of [`Material::pressure`]; the laws here override it.
    fn pressure_derivative(&self, j: f64) -> f64 {
        const H: f64 = 1e-6;
        (self.pressure(j + H) - self.pressure(j - H)) / (2.0 * H)
    }
    /// Volumetric energy U(J) per unit reference volume, with U' = [`Material::pressure`]: the
    /// part of Ψ that the averaged-volume elements (tet4_anp, tet4_ianp, hex8_full) replace by
    /// an averaged one (element::tet4, element::hex8_full).
    fn volumetric_energy(&self, j: f64) -> f64;
    /// Bulk modulus κ = U''(1) = p'(1) (IANP turns an averaged pressure into J̃ = p̃/κ + 1).
    fn bulk_modulus(&self) -> f64;
}

/// t += b ∂cof(F)/∂F, in the layout of [`Material::tangent`]:
/// ∂C_iJ/∂F_kL = ε_ikm ε_JLn F_mn (zero where i = k or J = L).
pub fn add_cofactor_derivative(t: &mut [[f64; 9]; 9], f: &Mat3, b: f64) {
    // ε_ijm for i ≠ j: m = 3 − i − j, sign +1 for cyclic (i, j, m)
    let eps = |i: usize, j: usize| -> (usize, f64) { (3 - i - j, if (j + 3 - i) % 3 == 1 { 1.0 } else { -1.0 }) };
    for (r, row) in t.iter_mut().enumerate() {
        let (i, cap_j) = (r / 3, r % 3);
        for (s, v) in row.iter_mut().enumerate() {
            let (k, cap_l) = (s / 3, s % 3);
            if i != k && cap_j != cap_l {
                let ((m, e1), (n, e2)) = (eps(i, k), eps(cap_j, cap_l));
                *v += b * e1 * e2 * f[(m, n)];
            }
        }
    }
}

/// J = det F as row 0 of F · row 0 of cof(F) (the kernels' one form of it; `det_lanes` is the
/// same per lane).
#[inline(always)]
pub fn det_from_cofactor(f: &Mat3, cof: &Mat3) -> f64 {
    f[(0, 0)] * cof[(0, 0)] + f[(0, 1)] * cof[(0, 1)] + f[(0, 2)] * cof[(0, 2)]
}

/// Cofactor matrix cof(F) = J F⁻ᵀ (no division: well defined for every F).
#[inline(always)]
pub fn cofactor(f: &Mat3) -> Mat3 {
    Mat3::new(
        f[(1, 1)] * f[(2, 2)] - f[(1, 2)] * f[(2, 1)],
        f[(1, 2)] * f[(2, 0)] - f[(1, 0)] * f[(2, 2)],
        f[(1, 0)] * f[(2, 1)] - f[(1, 1)] * f[(2, 0)],
        f[(0, 2)] * f[(2, 1)] - f[(0, 1)] * f[(2, 2)],
        f[(0, 0)] * f[(2, 2)] - f[(0, 2)] * f[(2, 0)],
        f[(0, 1)] * f[(2, 0)] - f[(0, 0)] * f[(2, 1)],
        f[(0, 1)] * f[(1, 2)] - f[(0, 2)] * f[(1, 1)],
        f[(0, 2)] * f[(1, 0)] - f[(0, 0)] * f[(1, 2)],
        f[(0, 0)] * f[(1, 1)] - f[(0, 1)] * f[(1, 0)],
    )
}

/// Decoupled nearly incompressible neo-Hookean (docs/algorithms.md §1):
/// Ψ = μ/2 (J^(−2/3) tr C − 3) + κ/2 (J − 1)²,
/// S = μ J^(−2/3) (I − ⅓ tr(C) C⁻¹) + κ J (J − 1) C⁻¹.
/// In first Piola–Kirchhoff form, with F⁻ᵀ = cof(F)/J:
/// P = μ J^(−2/3) (F − ⅓ tr(C) F⁻ᵀ) + κ J (J − 1) F⁻ᵀ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeoHookean {
    pub mu: f64,
    pub kappa: f64,
}

impl NeoHookean {
    pub fn from_elastic(e: &Elastic) -> Self {
        NeoHookean { mu: e.mu(), kappa: e.kappa() }
    }
}

/// J^(−2/3) without a libm call (the cube root was the most expensive operation of the kernel):
/// y ≈ J^(−1/3) from the exponent bits, then Newton steps y ← y (4 − J y³) / 3, which double the
/// correct digits each (initial error < 4 %: four steps reach round-off for 1e-3 < J < 1e3).
/// Non-positive or non-finite J gives NaN, as `cbrt` would for J^(−2/3) of an inverted element.
#[inline(always)]
pub fn j_m23(j: f64) -> f64 {
    // Bits of J^(−1/3) ≈ magic − bits(J)/3 (the exponent is divided by −3 in the bit pattern).
    let mut y = f64::from_bits(0x553F_0000_0000_0000u64.wrapping_sub(j.to_bits() / 3));
    for _ in 0..4 {
        y *= (4.0 - j * y * y * y) * (1.0 / 3.0);
    }
    if j > 0.0 && j.is_finite() {
        y * y
    } else {
        f64::NAN
    }
}

impl Material for NeoHookean {
    fn energy(&self, f: &Mat3) -> f64 {
        let j = f.determinant();
        let tr_c = f.norm_squared();
        0.5 * self.mu * (j_m23(j) * tr_c - 3.0) + 0.5 * self.kappa * (j - 1.0) * (j - 1.0)
    }
    #[inline(always)]
    fn pk1(&self, f: &Mat3) -> Mat3 {
        self.pk1_and_j(f).0
    }
    #[inline(always)]
    fn pk1_with_cofactor(&self, f: &Mat3, cof: &Mat3, j: f64) -> Mat3 {
        let tr_c = f.norm_squared();
        let a = self.mu * j_m23(j);
        // P = a F + (κ (J − 1) − a tr C / (3J)) cof(F)
        let b = self.kappa * (j - 1.0) - a * tr_c / (3.0 * j);
        f * a + cof * b
    }
    #[inline(always)]
    fn pk1_lanes(&self, f: &Mat3Lanes, cof: &Mat3Lanes, j: &Lanes) -> Mat3Lanes {
        let (mut a, mut b) = ([0.0; 8], [0.0; 8]);
        for g in 0..8 {
            // tr C summed as nalgebra's `norm_squared` sums F (column by column, each column
            // (F_0c² + F_1c²) + F_2c²), so that each lane is bit-identical to `pk1_with_cofactor`
            let col = |c: usize| f[0][c][g] * f[0][c][g] + f[1][c][g] * f[1][c][g] + f[2][c][g] * f[2][c][g];
            let tr_c = (col(0) + col(1)) + col(2);
            a[g] = self.mu * j_m23(j[g]);
            b[g] = self.kappa * (j[g] - 1.0) - a[g] * tr_c / (3.0 * j[g]);
        }
        let mut p = [[[0.0; 8]; 3]; 3];
        for r in 0..3 {
            for c in 0..3 {
                for g in 0..8 {
                    p[r][c][g] = f[r][c][g] * a[g] + cof[r][c][g] * b[g];
                }
            }
        }
        p
    }
    /// With P = a F + b C (C = cof F, a = μ J^(−2/3), b = κ (J − 1) − a tr(FᵀF)/(3J)) and
    /// ∂J/∂F = C, ∂a/∂F = −(2a/3J) C, ∂C_iJ/∂F_jL = ε_ijm ε_JLn F_mn:
    /// A = a I ⊗ I − (2a/3J)(F ⊗ C + C ⊗ F) + (κ + 5a tr(FᵀF)/(9J²)) C ⊗ C + b ∂C/∂F.
    fn tangent(&self, f: &Mat3) -> [[f64; 9]; 9] {
        let c = cofactor(f);
        let j = det_from_cofactor(f, &c);
        let tr = f.norm_squared();
        let a = self.mu * j_m23(j);
        let b = self.kappa * (j - 1.0) - a * tr / (3.0 * j);
        let fc = -2.0 * a / (3.0 * j);
        let cc = self.kappa + 5.0 * a * tr / (9.0 * j * j);
        let mut t = [[0.0; 9]; 9];
        for r in 0..9 {
            let (i, cap_j) = (r / 3, r % 3);
            for s in 0..9 {
                let (k, cap_l) = (s / 3, s % 3);
                let mut v = fc * (f[(i, cap_j)] * c[(k, cap_l)] + c[(i, cap_j)] * f[(k, cap_l)])
                    + cc * c[(i, cap_j)] * c[(k, cap_l)];
                if r == s {
                    v += a;
                }
                t[r][s] = v;
            }
        }
        add_cofactor_derivative(&mut t, f, b);
        t
    }
    #[inline(always)]
    fn pressure(&self, j: f64) -> f64 {
        self.kappa * (j - 1.0)
    }
    fn pressure_derivative(&self, _j: f64) -> f64 {
        self.kappa
    }
    /// U = κ/2 (J − 1)², the volumetric term of Ψ itself.
    fn volumetric_energy(&self, j: f64) -> f64 {
        0.5 * self.kappa * (j - 1.0) * (j - 1.0)
    }
    fn bulk_modulus(&self) -> f64 {
        self.kappa
    }
}

/// St Venant–Kirchhoff (the TL form of linear elasticity, docs/algorithms.md §1):
/// Ψ = λ/2 (tr E)² + μ E:E, S = λ tr(E) I + 2μ E, E = ½(C − I), P = F S.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StVenantKirchhoff {
    pub lambda: f64,
    pub mu: f64,
}

impl StVenantKirchhoff {
    pub fn from_elastic(e: &Elastic) -> Self {
        StVenantKirchhoff { lambda: e.lambda(), mu: e.mu() }
    }
    fn green(f: &Mat3) -> Mat3 {
        (f.transpose() * f - Mat3::identity()) * 0.5
    }
}

impl Material for StVenantKirchhoff {
    fn energy(&self, f: &Mat3) -> f64 {
        let e = Self::green(f);
        0.5 * self.lambda * e.trace().powi(2) + self.mu * e.norm_squared()
    }
    #[inline(always)]
    fn pk1(&self, f: &Mat3) -> Mat3 {
        let e = Self::green(f);
        let s = Mat3::identity() * (self.lambda * e.trace()) + e * (2.0 * self.mu);
        f * s
    }
    fn pressure(&self, j: f64) -> f64 {
        (self.lambda + 2.0 * self.mu / 3.0) * (j - 1.0)
    }
    fn pressure_derivative(&self, _j: f64) -> f64 {
        self.bulk_modulus()
    }
    /// U = κ/2 (J − 1)², κ = λ + 2μ/3: Ψ − U is then μ |dev ε|² to first order (Ψ is not split
    /// exactly; the averaged elements stay variational with this U, see element::tet4).
    fn volumetric_energy(&self, j: f64) -> f64 {
        0.5 * self.bulk_modulus() * (j - 1.0) * (j - 1.0)
    }
    fn bulk_modulus(&self) -> f64 {
        self.lambda + 2.0 * self.mu / 3.0
    }
}

/// Cauchy stress σ = P Fᵀ / J and its von Mises equivalent.
pub fn von_mises(f: &Mat3, p: &Mat3) -> f64 {
    let j = f.determinant();
    let s = p * f.transpose() / j;
    let dev = s - Mat3::identity() * (s.trace() / 3.0);
    (1.5 * dev.norm_squared()).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::SymmetricEigen;

    fn sample_f() -> Vec<Mat3> {
        vec![
            Mat3::new(1.1, 0.2, -0.05, 0.03, 0.95, 0.1, -0.08, 0.12, 1.05),
            Mat3::new(0.7, -0.3, 0.1, 0.25, 1.3, 0.0, 0.1, -0.2, 0.9),
            // a rotation times a stretch
            nalgebra::Rotation3::from_euler_angles(0.4, -0.7, 1.1).into_inner()
                * Mat3::new(1.4, 0.1, 0.0, 0.1, 0.8, 0.05, 0.0, 0.05, 0.95),
        ]
    }

    /// The closed-form tangent against central differences of the stress (the trait's default).
    fn check_tangent<M: Material>(m: &M) {
        struct Fd<M>(M);
        impl<M: Material> Material for Fd<M> {
            fn energy(&self, f: &Mat3) -> f64 {
                self.0.energy(f)
            }
            fn pk1(&self, f: &Mat3) -> Mat3 {
                self.0.pk1(f)
            }
            fn pressure(&self, j: f64) -> f64 {
                self.0.pressure(j)
            }
            fn volumetric_energy(&self, j: f64) -> f64 {
                self.0.volumetric_energy(j)
            }
            fn bulk_modulus(&self) -> f64 {
                self.0.bulk_modulus()
            }
        }
        impl<M: Copy> Clone for Fd<M> {
            fn clone(&self) -> Self {
                *self
            }
        }
        impl<M: Copy> Copy for Fd<M> {}
        for f in sample_f() {
            let (exact, fd) = (m.tangent(&f), Fd(*m).tangent(&f));
            let scale = fd.iter().flatten().fold(0.0f64, |s, v| s.max(v.abs()));
            for r in 0..9 {
                for s in 0..9 {
                    assert!(
                        (exact[r][s] - fd[r][s]).abs() < 1e-6 * scale,
                        "A[{r}][{s}] {} vs {}",
                        exact[r][s],
                        fd[r][s]
                    );
                }
            }
        }
    }

    #[test]
    fn neo_hookean_tangent_is_the_stress_derivative() {
        // (SVK uses the difference default itself: nothing to compare)
        check_tangent(&materials().0);
    }

    fn materials() -> (NeoHookean, StVenantKirchhoff) {
        let e = Elastic { youngs_modulus: 3000.0, poisson_ratio: 0.49, density: 1000.0 };
        (NeoHookean::from_elastic(&e), StVenantKirchhoff::from_elastic(&e))
    }

    /// Ψ as a function of E: F = U = C^(1/2) (Ψ is objective, so the rotation does not matter).
    fn energy_of_green<M: Material>(m: &M, e: &Mat3) -> f64 {
        let c = Mat3::identity() + e * 2.0;
        let eig = SymmetricEigen::new(c);
        let sqrt = Mat3::from_diagonal(&eig.eigenvalues.map(f64::sqrt));
        let u = eig.eigenvectors * sqrt * eig.eigenvectors.transpose();
        m.energy(&u)
    }

    fn check_pk2_is_energy_derivative<M: Material>(m: &M) {
        for f in sample_f() {
            let e0 = (f.transpose() * f - Mat3::identity()) * 0.5;
            let s = m.pk2(&f);
            let h = 1e-6;
            let scale = s.norm().max(1.0);
            for i in 0..3 {
                for j in i..3 {
                    // symmetric perturbation: dΨ = S:dE with dE_ij = dE_ji = h/2 (i≠j)
                    let mut de = Mat3::zeros();
                    if i == j {
                        de[(i, i)] = h;
                    } else {
                        de[(i, j)] = 0.5 * h;
                        de[(j, i)] = 0.5 * h;
                    }
                    let fd = (energy_of_green(m, &(e0 + de)) - energy_of_green(m, &(e0 - de))) / (2.0 * h);
                    let an = if i == j { s[(i, i)] } else { 0.5 * (s[(i, j)] + s[(j, i)]) };
                    assert!((fd - an).abs() < 1e-6 * scale, "S[{i}{j}]: fd {fd} analytic {an}");
                }
            }
            // S is symmetric
            assert!((s - s.transpose()).norm() < 1e-10 * scale);
        }
    }

    fn check_pk1_is_energy_derivative<M: Material>(m: &M) {
        for f in sample_f() {
            let p = m.pk1(&f);
            let h = 1e-6;
            for i in 0..3 {
                for j in 0..3 {
                    let mut df = Mat3::zeros();
                    df[(i, j)] = h;
                    let fd = (m.energy(&(f + df)) - m.energy(&(f - df))) / (2.0 * h);
                    assert!((fd - p[(i, j)]).abs() < 1e-6 * p.norm().max(1.0), "P[{i}{j}] fd {fd} vs {}", p[(i, j)]);
                }
            }
        }
    }

    #[test]
    fn neo_hookean_stress_is_energy_derivative() {
        let (nh, _) = materials();
        check_pk2_is_energy_derivative(&nh);
        check_pk1_is_energy_derivative(&nh);
    }

    #[test]
    fn svk_stress_is_energy_derivative() {
        let (_, svk) = materials();
        check_pk2_is_energy_derivative(&svk);
        check_pk1_is_energy_derivative(&svk);
    }

    #[test]
    fn neo_hookean_matches_spec_formula_for_s() {
        // S = μ J^(−2/3) (I − ⅓ tr(C) C⁻¹) + κ J (J − 1) C⁻¹, evaluated literally.
        let (nh, _) = materials();
        for f in sample_f() {
            let c = f.transpose() * f;
            let ci = c.try_inverse().unwrap();
            let j = f.determinant();
            let s_ref = (Mat3::identity() - ci * (c.trace() / 3.0)) * (nh.mu * j.powf(-2.0 / 3.0))
                + ci * (nh.kappa * j * (j - 1.0));
            assert!((nh.pk2(&f) - s_ref).norm() < 1e-9 * s_ref.norm());
        }
    }

    #[test]
    fn fast_j_m23_matches_powf() {
        let mut worst: f64 = 0.0;
        let mut j: f64 = 1e-3;
        while j < 1e3 {
            let exact = j.powf(-2.0 / 3.0);
            worst = worst.max((j_m23(j) - exact).abs() / exact);
            j *= 1.0007;
        }
        assert!(worst < 2e-15, "relative error {worst:e}");
        assert!(j_m23(0.0).is_nan() && j_m23(-0.5).is_nan() && j_m23(f64::NAN).is_nan());
    }

    #[test]
    fn pressure_is_volumetric_energy_derivative() {
        let (nh, svk) = materials();
        let check = |p: &dyn Fn(f64) -> f64, u: &dyn Fn(f64) -> f64, k: f64| {
            for j in [0.7, 0.95, 1.0, 1.1, 1.6] {
                let h = 1e-6;
                let fd = (u(j + h) - u(j - h)) / (2.0 * h);
                assert!((fd - p(j)).abs() < 1e-6 * k, "p({j}) = {} vs dU/dJ {fd}", p(j));
            }
            assert!(u(1.0) == 0.0 && p(1.0) == 0.0);
            assert!(((p(1.0 + 1e-4) - p(1.0 - 1e-4)) / 2e-4 - k).abs() < 1e-9 * k);
        };
        check(&|j| nh.pressure(j), &|j| nh.volumetric_energy(j), nh.bulk_modulus());
        check(&|j| svk.pressure(j), &|j| svk.volumetric_energy(j), svk.bulk_modulus());
        // The neo-Hookean volumetric energy is exactly Ψ's: Ψ(J^(1/3) I) = U(J).
        for j in [0.8f64, 1.3] {
            let f = Mat3::identity() * j.cbrt();
            assert!((nh.energy(&f) - nh.volumetric_energy(j)).abs() < 1e-9 * nh.kappa);
        }
    }

    #[test]
    fn rigid_rotation_gives_zero_stress() {
        let (nh, svk) = materials();
        let r = nalgebra::Rotation3::from_euler_angles(0.3, 1.2, -2.0).into_inner();
        let r90 = nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), std::f64::consts::FRAC_PI_2)
            .into_inner();
        for q in [r, r90] {
            assert!(nh.pk1(&q).norm() < 1e-10);
            assert!(svk.pk1(&q).norm() < 1e-10);
            assert!(nh.energy(&q).abs() < 1e-10);
        }
    }

    #[test]
    fn small_strain_limit_is_linear_elasticity() {
        // Both materials reduce to Hooke's law: σ = λ tr(ε) I + 2μ ε for small ε.
        let e = Elastic { youngs_modulus: 3000.0, poisson_ratio: 0.3, density: 1000.0 };
        let nh = NeoHookean::from_elastic(&e);
        let svk = StVenantKirchhoff::from_elastic(&e);
        let eps = Mat3::new(1.0, 0.3, -0.2, 0.3, -0.5, 0.4, -0.2, 0.4, 0.7) * 1e-7;
        let f = Mat3::identity() + eps;
        let hooke = Mat3::identity() * (e.lambda() * eps.trace()) + eps * (2.0 * e.mu());
        for p in [nh.pk1(&f), svk.pk1(&f)] {
            assert!((p - hooke).norm() < 1e-5 * hooke.norm(), "{p} vs {hooke}");
        }
    }
}
