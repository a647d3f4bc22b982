//! Smoothing kernels in two dimensions, all written with the support radius
//! `h` (W = 0 for r ≥ h), which is also the neighbour-grid cell size.
//!
//! Departure from the seed: its spiky kernel (h − r)² carries the factor
//! 4/(πh³), which does not integrate to one in 2D. ∫₀ʰ (h − r)² 2πr dr = πh⁴/6,
//! so the 2D normalisation is 6/(πh⁴) and the gradient factor −12/(πh⁴)
//! (test `kernels_integrate_to_one`).

use crate::lanes::Lane;
use serde::{Deserialize, Serialize};
use std::f32::consts::PI;

/// Which kernel an SPH solver uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum KernelKind {
    /// The seed's kernel σ(h − r)², correctly normalised for 2D.
    Spiky,
    /// Monaghan's cubic B-spline (Monaghan 1992), support 2ℓ = h. The default: at
    /// h = 2.5Δx its lattice pressure-gradient moment is within 0.2% of exact
    /// (Wendland C2 is 4.7% low there), which the hydrostatic test needs.
    #[default]
    CubicSpline,
    /// Wendland C2 (Wendland 1995; Dehnen & Aly 2012): smooth, no pairing instability;
    /// accurate from h ≈ 3Δx.
    WendlandC2,
}

impl KernelKind {
    /// All kernels, for menus.
    pub const ALL: [KernelKind; 3] = [
        KernelKind::Spiky,
        KernelKind::CubicSpline,
        KernelKind::WendlandC2,
    ];

    /// Display name.
    pub fn label(self) -> &'static str {
        match self {
            KernelKind::Spiky => "spiky (h−r)²",
            KernelKind::CubicSpline => "cubic spline",
            KernelKind::WendlandC2 => "Wendland C2",
        }
    }
}

/// A radial kernel with support radius `h`.
pub trait Kernel: Copy + Send + Sync {
    /// Support radius h (m).
    fn support(&self) -> f32;
    /// W(r) for 0 ≤ r; zero for r ≥ h.
    fn w(&self, r: f32) -> f32;
    /// dW/dr (≤ 0); zero for r ≥ h. ∇ᵢW(xᵢ − xⱼ) = dW/dr · (xᵢ − xⱼ)/r.
    fn dw(&self, r: f32) -> f32;
    /// [`Kernel::w`] on the lanes of a SIMD pack of distances at once (eight or
    /// four), the same operations lane by lane (bit-identical results), for the
    /// SIMD neighbour loops.
    fn w_pack<L: Lane>(&self, r: L) -> L;
    /// [`Kernel::dw`] on a pack of distances at once.
    fn dw_pack<L: Lane>(&self, r: L) -> L;
}

/// σ(h − r)², σ = 6/(πh⁴).
#[derive(Debug, Clone, Copy)]
pub struct Spiky {
    h: f32,
    sigma: f32,
}

impl Spiky {
    /// Kernel of support `h`.
    pub fn new(h: f32) -> Self {
        Spiky {
            h,
            sigma: 6.0 / (PI * h.powi(4)),
        }
    }
}

impl Kernel for Spiky {
    #[inline(always)]
    fn support(&self) -> f32 {
        self.h
    }
    #[inline(always)]
    fn w(&self, r: f32) -> f32 {
        let d = (self.h - r).max(0.0);
        self.sigma * d * d
    }
    #[inline(always)]
    fn dw(&self, r: f32) -> f32 {
        let d = (self.h - r).max(0.0);
        -2.0 * self.sigma * d
    }
    #[inline(always)]
    fn w_pack<L: Lane>(&self, r: L) -> L {
        let d = (L::splat(self.h) - r).max(L::ZERO);
        L::splat(self.sigma) * d * d
    }
    #[inline(always)]
    fn dw_pack<L: Lane>(&self, r: L) -> L {
        let d = (L::splat(self.h) - r).max(L::ZERO);
        L::splat(-2.0 * self.sigma) * d
    }
}

/// Cubic B-spline, smoothing length ℓ = h/2, σ = 10/(7πℓ²) (Monaghan 1992, eq. 2.6 in 2D).
#[derive(Debug, Clone, Copy)]
pub struct CubicSpline {
    h: f32,
    inv_l: f32,
    sigma: f32,
}

impl CubicSpline {
    /// Kernel of support `h`.
    pub fn new(h: f32) -> Self {
        let l = 0.5 * h;
        CubicSpline {
            h,
            inv_l: 1.0 / l,
            sigma: 10.0 / (7.0 * PI * l * l),
        }
    }
}

impl Kernel for CubicSpline {
    #[inline(always)]
    fn support(&self) -> f32 {
        self.h
    }
    // Branch-free form of the B-spline: ¼(2 − q)₊³ − (1 − q)₊³ (vectorises).
    #[inline(always)]
    fn w(&self, r: f32) -> f32 {
        let q = r * self.inv_l;
        let a = (2.0 - q).max(0.0);
        let b = (1.0 - q).max(0.0);
        self.sigma * (0.25 * a * a * a - b * b * b)
    }
    #[inline(always)]
    fn dw(&self, r: f32) -> f32 {
        let q = r * self.inv_l;
        let a = (2.0 - q).max(0.0);
        let b = (1.0 - q).max(0.0);
        self.sigma * self.inv_l * (3.0 * b * b - 0.75 * a * a)
    }
    #[inline(always)]
    fn w_pack<L: Lane>(&self, r: L) -> L {
        let q = r * L::splat(self.inv_l);
        let a = (L::splat(2.0) - q).max(L::ZERO);
        let b = (L::splat(1.0) - q).max(L::ZERO);
        L::splat(self.sigma) * (L::splat(0.25) * a * a * a - b * b * b)
    }
    #[inline(always)]
    fn dw_pack<L: Lane>(&self, r: L) -> L {
        let q = r * L::splat(self.inv_l);
        let a = (L::splat(2.0) - q).max(L::ZERO);
        let b = (L::splat(1.0) - q).max(L::ZERO);
        L::splat(self.sigma * self.inv_l) * (L::splat(3.0) * b * b - L::splat(0.75) * a * a)
    }
}

/// Wendland C2 in 2D: σ(1 − q)⁴(1 + 4q), q = r/h, σ = 7/(πh²).
#[derive(Debug, Clone, Copy)]
pub struct WendlandC2 {
    h: f32,
    inv_h: f32,
    sigma: f32,
}

impl WendlandC2 {
    /// Kernel of support `h`.
    pub fn new(h: f32) -> Self {
        WendlandC2 {
            h,
            inv_h: 1.0 / h,
            sigma: 7.0 / (PI * h * h),
        }
    }
}

impl Kernel for WendlandC2 {
    #[inline(always)]
    fn support(&self) -> f32 {
        self.h
    }
    #[inline(always)]
    fn w(&self, r: f32) -> f32 {
        let q = (r * self.inv_h).min(1.0);
        let t = 1.0 - q;
        let t2 = t * t;
        self.sigma * t2 * t2 * (1.0 + 4.0 * q)
    }
    #[inline(always)]
    fn dw(&self, r: f32) -> f32 {
        let q = (r * self.inv_h).min(1.0);
        let t = 1.0 - q;
        -20.0 * self.sigma * self.inv_h * q * t * t * t
    }
    #[inline(always)]
    fn w_pack<L: Lane>(&self, r: L) -> L {
        let q = (r * L::splat(self.inv_h)).min(L::splat(1.0));
        let t = L::splat(1.0) - q;
        let t2 = t * t;
        L::splat(self.sigma) * t2 * t2 * (L::splat(1.0) + L::splat(4.0) * q)
    }
    #[inline(always)]
    fn dw_pack<L: Lane>(&self, r: L) -> L {
        let q = (r * L::splat(self.inv_h)).min(L::splat(1.0));
        let t = L::splat(1.0) - q;
        L::splat(-20.0 * self.sigma * self.inv_h) * q * t * t * t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lanes::{Half, Pack};
    use glam::Vec2;

    /// Midpoint-rule integral of W over the disc of radius h.
    fn integral<K: Kernel>(k: K) -> f64 {
        let n = 4000;
        let h = k.support() as f64;
        let dr = h / n as f64;
        (0..n)
            .map(|i| {
                let r = (i as f64 + 0.5) * dr;
                k.w(r as f32) as f64 * 2.0 * std::f64::consts::PI * r * dr
            })
            .sum()
    }

    #[test]
    fn kernels_integrate_to_one() {
        for h in [0.05_f32, 1.0, 3.0] {
            assert!((integral(Spiky::new(h)) - 1.0).abs() < 1e-3);
            assert!((integral(CubicSpline::new(h)) - 1.0).abs() < 1e-3);
            assert!((integral(WendlandC2::new(h)) - 1.0).abs() < 1e-3);
        }
    }

    #[test]
    fn packed_forms_equal_the_scalar_ones() {
        fn check<K: Kernel>(k: K) {
            let h = k.support();
            const L: usize = crate::lanes::LANES;
            for c in 0..80 {
                let r: [f32; L] = std::array::from_fn(|l| (c * L + l) as f32 * 1.3 * h / 320.0);
                let (w, dw) = (k.w_pack(Pack::from(r)), k.dw_pack(Pack::from(r)));
                let (w, dw) = (w.to_array(), dw.to_array());
                // The four-lane form of the pair terms' short chunks, too.
                let r4: [f32; 4] = std::array::from_fn(|l| r[l]);
                let (w4, dw4) = (k.w_pack(Half::from(r4)), k.dw_pack(Half::from(r4)));
                let (w4, dw4) = (w4.to_array(), dw4.to_array());
                for (l, &rl) in r.iter().enumerate() {
                    assert_eq!(w[l].to_bits(), k.w(rl).to_bits(), "w({rl})");
                    assert_eq!(dw[l].to_bits(), k.dw(rl).to_bits(), "dw({rl})");
                    if l < 4 {
                        assert_eq!(w4[l].to_bits(), k.w(rl).to_bits(), "w({rl}), 4 lanes");
                        assert_eq!(dw4[l].to_bits(), k.dw(rl).to_bits(), "dw({rl}), 4 lanes");
                    }
                }
            }
        }
        check(Spiky::new(0.7));
        check(CubicSpline::new(0.05));
        check(WendlandC2::new(2.0));
    }

    /// The force loop relies on it: it masks only r ≈ 0 and lanes outside the
    /// candidate range, not r ≥ h.
    #[test]
    fn kernels_and_gradients_vanish_beyond_the_support() {
        fn check<K: Kernel>(k: K) {
            let h = k.support();
            for c in 0..=1000 {
                let r = h * (1.0 + 1e-6) + c as f32 * 3.0 * h / 1000.0;
                assert_eq!(k.w(r), 0.0, "w({r}), h = {h}");
                assert_eq!(k.dw(r), 0.0, "dw({r}), h = {h}");
            }
        }
        for h in [0.011, 0.05, 0.7, 2.0] {
            check(Spiky::new(h));
            check(CubicSpline::new(h));
            check(WendlandC2::new(h));
        }
    }

    #[test]
    fn seed_normalisation_is_wrong_in_2d() {
        // The seed's 4/(πh³) factor: its integral is 2h/3, not 1 — proves why we changed it.
        let h = 0.5_f64;
        let seed = integral(Spiky::new(h as f32)) * (4.0 / (std::f64::consts::PI * h.powi(3)))
            / (6.0 / (std::f64::consts::PI * h.powi(4)));
        assert!((seed - 2.0 * h / 3.0).abs() < 1e-3);
        assert!((seed - 1.0).abs() > 0.1);
    }

    fn check_gradient<K: Kernel>(k: K) {
        // dW/dr against central finite differences.
        let h = k.support();
        for i in 1..40 {
            let r = h * i as f32 / 41.0;
            let e = 1e-3 * h;
            let fd = (k.w(r + e) - k.w(r - e)) / (2.0 * e);
            let scale = k.w(0.0) / h;
            assert!(
                (fd - k.dw(r)).abs() < 2e-3 * scale,
                "r={r} fd={fd} dw={}",
                k.dw(r)
            );
        }
        assert_eq!(k.w(h * 1.01), 0.0);
        assert_eq!(k.dw(h * 1.01), 0.0);
    }

    #[test]
    fn gradients_match_finite_differences() {
        check_gradient(Spiky::new(0.3));
        check_gradient(CubicSpline::new(0.3));
        check_gradient(WendlandC2::new(0.3));
    }

    fn gradient_sum<K: Kernel>(k: K, spacing: f32, offset: Vec2) -> (f32, f32) {
        // Σⱼ ∇W(x − xⱼ) over a full lattice neighbourhood: zero by symmetry of
        // the lattice around a lattice point, and a partition of unity Σ Vⱼ W ≈ 1.
        let n = (k.support() / spacing).ceil() as i32 + 1;
        let mut g = Vec2::ZERO;
        let mut sum_w = 0.0;
        let mut scale = 0.0;
        for i in -n..=n {
            for j in -n..=n {
                let d = offset - Vec2::new(i as f32, j as f32) * spacing;
                let r = d.length();
                sum_w += spacing * spacing * k.w(r);
                if r > 0.0 {
                    let gi = d / r * k.dw(r) * spacing * spacing;
                    g += gi;
                    scale += gi.length();
                }
            }
        }
        (g.length() / scale, sum_w)
    }

    #[test]
    fn gradient_sums_vanish_over_a_full_neighbourhood() {
        for (s, name) in [(0.4_f32, "2.5 spacings"), (0.3, "3.3 spacings")] {
            for (g, w) in [
                gradient_sum(WendlandC2::new(1.0), s, Vec2::ZERO),
                gradient_sum(CubicSpline::new(1.0), s, Vec2::ZERO),
                gradient_sum(Spiky::new(1.0), s, Vec2::ZERO),
            ] {
                assert!(g < 1e-5, "{name}: relative gradient sum {g}");
                assert!((w - 1.0).abs() < 0.06, "{name}: partition of unity {w}");
            }
        }
    }
}
