//! Per-pair random streams that do not depend on thread scheduling.
//!
//! Every random decision about pair `i` of split `s` under master seed `S`
//! comes from its own PCG-64 stream, keyed by `(S, s, i, purpose)`: the pose
//! and lighting, the star field, the visible sensor noise, the IR noise, the
//! perturbation and the other objects' poses each draw from a different
//! stream. So pair `i` is the same whether it is rendered alone, first, last
//! or on another thread, and switching the star field off does not shift the
//! noise of anything else.
//!
//! Only integer arithmetic, IEEE-exact `+ - * / sqrt` and `libm` (pure Rust,
//! the same bits on every target) turn the streams into numbers; `std`'s
//! `ln`/`exp` call the platform's maths library and are avoided where they
//! would decide a pixel value.

use rand_core::Rng;
use rand_pcg::Pcg64;

/// What a stream is used for; each purpose gets its own stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Purpose {
    /// Pose, sun and Earth directions.
    Scene = 1,
    /// Star positions and brightness.
    Stars = 2,
    /// Visible sensor noise.
    VisibleNoise = 3,
    /// IR (NETD) noise.
    InfraredNoise = 4,
    /// Noise of the visible perturbation conditions.
    Perturbation = 5,
    /// Poses of the other objects of a multi-object scene.
    Objects = 6,
}

/// SplitMix64's finaliser: a bijection on `u64` that mixes every input bit
/// into every output bit.
pub(crate) const fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A random stream for one purpose of one pair.
#[derive(Debug, Clone)]
pub(crate) struct PairRng {
    pcg: Pcg64,
    spare_normal: Option<f64>,
}

impl PairRng {
    /// The stream of `purpose` for pair `index` of the split tagged
    /// `split_tag` under `master_seed`.
    pub(crate) fn new(master_seed: u64, split_tag: u64, index: u64, purpose: Purpose) -> Self {
        let a = mix64(master_seed ^ mix64(split_tag));
        let b = mix64(a ^ mix64(index.wrapping_add(0x5851_F42D_4C95_7F2D)));
        let c = mix64(b ^ purpose as u64);
        let state = (u128::from(b) << 64) | u128::from(c);
        let stream = (u128::from(a) << 64) | u128::from(mix64(c ^ index));
        Self { pcg: Pcg64::new(state, stream), spare_normal: None }
    }

    /// A stream seeded directly (for tests).
    #[cfg(test)]
    pub(crate) fn from_seed(seed: u64) -> Self {
        Self::new(seed, 0, 0, Purpose::Scene)
    }

    /// The next 64 random bits.
    pub(crate) fn next_u64(&mut self) -> u64 {
        self.pcg.next_u64()
    }

    /// Uniform on `[0, 1)` with 53 random bits.
    pub(crate) fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform on `[lo, hi)`.
    pub(crate) fn uniform_in(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Standard normal (Marsaglia's polar method; `libm::log`).
    pub(crate) fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare_normal.take() {
            return z;
        }
        loop {
            let u = 2.0 * self.uniform() - 1.0;
            let v = 2.0 * self.uniform() - 1.0;
            let s = u * u + v * v;
            if s > 0.0 && s < 1.0 {
                let f = (-2.0 * libm::log(s) / s).sqrt();
                self.spare_normal = Some(v * f);
                return u * f;
            }
        }
    }

    /// Poisson with mean `lambda` (`lambda <= 0` gives 0). Knuth's product
    /// method below 10, Hörmann's PTRS transformed rejection above (the
    /// algorithm numpy uses), both on `libm`.
    pub(crate) fn poisson(&mut self, lambda: f64) -> u64 {
        if lambda <= 0.0 || lambda.is_nan() {
            return 0;
        }
        if lambda < 10.0 {
            let limit = libm::exp(-lambda);
            let mut k = 0u64;
            let mut product = self.uniform();
            while product > limit {
                k += 1;
                product *= self.uniform();
            }
            return k;
        }
        let slam = lambda.sqrt();
        let loglam = libm::log(lambda);
        let b = 0.931 + 2.53 * slam;
        let a = -0.059 + 0.02483 * b;
        let invalpha = 1.1239 + 1.1328 / (b - 3.4);
        let vr = 0.9277 - 3.6224 / (b - 2.0);
        loop {
            let u = self.uniform() - 0.5;
            let v = self.uniform();
            let us = 0.5 - u.abs();
            let k = libm::floor((2.0 * a / us + b) * u + lambda + 0.43);
            if us >= 0.07 && v <= vr {
                return k as u64;
            }
            if k < 0.0 || (us < 0.013 && v > us) {
                continue;
            }
            let lhs = libm::log(v) + libm::log(invalpha) - libm::log(a / (us * us) + b);
            let rhs = -lambda + k * loglam - libm::lgamma(k + 1.0);
            if lhs <= rhs {
                return k as u64;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mean_and_variance(samples: &[f64]) -> (f64, f64) {
        let n = samples.len() as f64;
        let mean = samples.iter().sum::<f64>() / n;
        let var = samples.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0);
        (mean, var)
    }

    #[test]
    fn streams_differ_by_every_key_and_repeat_for_the_same_key() {
        let first = |seed, split, index, purpose| PairRng::new(seed, split, index, purpose).next_u64();
        let base = first(7, 1, 3, Purpose::Scene);
        assert_eq!(base, first(7, 1, 3, Purpose::Scene));
        assert_ne!(base, first(8, 1, 3, Purpose::Scene));
        assert_ne!(base, first(7, 2, 3, Purpose::Scene));
        assert_ne!(base, first(7, 1, 4, Purpose::Scene));
        assert_ne!(base, first(7, 1, 3, Purpose::Stars));
    }

    #[test]
    fn uniform_normal_and_poisson_have_their_moments() {
        let mut rng = PairRng::from_seed(11);
        let u: Vec<f64> = (0..200_000).map(|_| rng.uniform()).collect();
        let (m, v) = mean_and_variance(&u);
        assert!((m - 0.5).abs() < 0.005 && (v - 1.0 / 12.0).abs() < 0.002, "uniform {m} {v}");
        assert!(u.iter().all(|x| (0.0..1.0).contains(x)));

        let z: Vec<f64> = (0..200_000).map(|_| rng.normal()).collect();
        let (m, v) = mean_and_variance(&z);
        assert!(m.abs() < 0.01 && (v - 1.0).abs() < 0.02, "normal {m} {v}");

        for lambda in [0.5, 4.0, 9.9, 10.0, 37.0, 180.0] {
            let p: Vec<f64> = (0..100_000).map(|_| rng.poisson(lambda) as f64).collect();
            let (m, v) = mean_and_variance(&p);
            let scale = lambda.max(1.0);
            assert!(
                (m - lambda).abs() < 0.01 * scale && (v - lambda).abs() < 0.03 * scale,
                "poisson({lambda}): {m} {v}"
            );
        }
        assert_eq!(rng.poisson(0.0), 0);
        assert_eq!(rng.poisson(-3.0), 0);
    }
}
