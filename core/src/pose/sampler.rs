//! Minimal-sample draws for RANSAC: uniform, or PROSAC's progressive draws from the best-ranked
//! correspondences (Chum and Matas, "Matching with PROSAC - Progressive Sample Consensus",
//! CVPR 2005).
//!
//! PROSAC assumes the correspondences are sorted best first (the pipeline sorts them by match
//! score). It draws the first samples from the top `n = m` of them and widens `n` on a schedule
//! that makes the `T_N`-th sample as likely to come from any subset as uniform RANSAC would be.
//! With `T_n` the expected number of uniform samples out of `T_N` that lie in the top `n`
//! (Chum and Matas Eq. 3):
//!
//! ```text
//! T_n      = T_N  prod_{i=0}^{m-1} (n - i) / (N - i)
//! T_{n+1}  = T_n (n + 1) / (n + 1 - m)
//! T'_m     = 1,   T'_{n+1} = T'_n + ceil(T_{n+1} - T_n)
//! ```
//!
//! at iteration `t`, `n` grows while `t > T'_n`. A sample drawn in the iteration where `n` grew
//! holds the newly admitted correspondence `n - 1` and `m - 1` drawn from the `n - 1` before it;
//! every other sample is drawn uniformly from the top `n`. Once `n = N` every draw is uniform,
//! so PROSAC never does worse than RANSAC by more than the `T_N`-sample warm-up, and when the
//! ranking is informative (a weak matcher whose best-scored matches are several times more often
//! true than the rest) it finds an all-inlier sample orders of magnitude sooner.

use crate::rng::SplitMix64;

/// How RANSAC draws its minimal samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Sampling {
    /// Every sample uniform over all correspondences (OpenCV's `solvePnPRansac`).
    Uniform,
    /// PROSAC over correspondences sorted best first; after `growth_samples` (`T_N`) draws the
    /// sampling is uniform.
    Prosac {
        /// `T_N`, the draws after which PROSAC is uniform (Chum and Matas use 200 000).
        growth_samples: u32,
    },
}

impl Sampling {
    /// PROSAC with Chum and Matas' `T_N = 200 000`. Under a cap far below `T_N` the low-ranked
    /// correspondences are never drawn (at 2000 draws of 5 out of 50, only about the top 21); the
    /// pipeline's default ties `T_N` to the cap instead ([`crate::pose::ransac::RansacConfig::PAPER`]).
    pub const PROSAC: Self = Self::Prosac {
        growth_samples: 200_000,
    };
}

/// Draws minimal samples of `m` indices out of `N` under a [`Sampling`] rule.
#[derive(Debug, Clone)]
pub struct Sampler {
    rng: SplitMix64,
    total: usize,
    m: usize,
    prosac: bool,
    /// Current top set `n`.
    n: usize,
    /// Draws so far, `t`.
    t: u64,
    /// `T_n`.
    t_n: f64,
    /// `T'_n`.
    t_n_prime: u64,
}

impl Sampler {
    /// A sampler of `m` indices out of `total` seeded with `seed`.
    pub fn new(sampling: Sampling, total: usize, m: usize, seed: u64) -> Self {
        let (prosac, t_n) = match sampling {
            Sampling::Uniform => (false, 0.0),
            Sampling::Prosac { growth_samples } => {
                let mut t_n = f64::from(growth_samples.max(1));
                for i in 0..m {
                    t_n *= (m - i) as f64 / (total.max(m) - i) as f64;
                }
                (true, t_n)
            }
        };
        Self {
            rng: SplitMix64::new(seed),
            total,
            m,
            prosac,
            n: m.min(total),
            t: 0,
            t_n,
            t_n_prime: 1,
        }
    }

    /// The top set the last draw came from (`N` for uniform sampling).
    pub fn top_set(&self) -> usize {
        if self.prosac {
            self.n
        } else {
            self.total
        }
    }

    /// Fills `out` (`m` long) with distinct indices in `[0, N)`; `false` when `N < m` or
    /// `out.len() != m`.
    pub fn draw(&mut self, out: &mut [usize]) -> bool {
        if out.len() != self.m || self.total < self.m || self.m == 0 {
            return false;
        }
        if !self.prosac {
            return self.rng.distinct_indices(self.total, out);
        }
        self.t += 1;
        let mut grew = false;
        while self.t > self.t_n_prime && self.n < self.total {
            let next = self.t_n * (self.n + 1) as f64 / (self.n + 1 - self.m) as f64;
            self.t_n_prime += libm::ceil(next - self.t_n).max(0.0) as u64;
            self.t_n = next;
            self.n += 1;
            grew = true;
        }
        if grew && self.n > self.m {
            let (rest, last) = out.split_at_mut(self.m - 1);
            last[0] = self.n - 1;
            self.rng.distinct_indices(self.n - 1, rest)
        } else {
            self.rng.distinct_indices(self.n, out)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn distinct_and_below(s: &[usize], n: usize) -> bool {
        s.iter().all(|&i| i < n) && (1..s.len()).all(|k| !s[..k].contains(&s[k]))
    }

    #[test]
    fn uniform_draws_cover_every_index() {
        let mut s = Sampler::new(Sampling::Uniform, 20, 5, 7);
        let mut seen = [false; 20];
        let mut out = [0usize; 5];
        for _ in 0..200 {
            assert!(s.draw(&mut out));
            assert!(distinct_and_below(&out, 20));
            out.iter().for_each(|&i| seen[i] = true);
        }
        assert!(seen.iter().all(|&x| x));
        assert_eq!(s.top_set(), 20);
    }

    #[test]
    fn prosac_starts_at_the_top_and_grows_to_all() {
        let (total, m) = (50, 5);
        let mut s = Sampler::new(
            Sampling::Prosac {
                growth_samples: 2000,
            },
            total,
            m,
            3,
        );
        let mut out = [0usize; 5];
        assert!(s.draw(&mut out));
        let mut first = out;
        first.sort_unstable();
        assert_eq!(first, [0, 1, 2, 3, 4], "the first sample is the top m");
        let mut last_n = s.top_set();
        for _ in 0..3000 {
            assert!(s.draw(&mut out));
            let n = s.top_set();
            assert!(n >= last_n, "the top set never shrinks");
            assert!(distinct_and_below(&out, n), "{out:?} outside the top {n}");
            last_n = n;
        }
        assert_eq!(last_n, total, "after T_N draws every index is in play");
    }

    #[test]
    fn prosac_schedule_follows_t_n() {
        // T_N = 2000, N = 50, m = 5: T_n = 2000 C(n, 5) / C(50, 5), so the top 20 (T_20 = 14.6)
        // are in play after about 15 + 20 draws and the top 30 (T_30 = 134.5) after about 160.
        let mut s = Sampler::new(
            Sampling::Prosac {
                growth_samples: 2000,
            },
            50,
            5,
            11,
        );
        let mut out = [0usize; 5];
        let mut n_at = [0usize; 400];
        for n in n_at.iter_mut() {
            assert!(s.draw(&mut out));
            *n = s.top_set();
        }
        assert!(
            (18..=24).contains(&n_at[30]),
            "n after 31 draws: {}",
            n_at[30]
        );
        assert!(
            (28..=33).contains(&n_at[160]),
            "n after 161 draws: {}",
            n_at[160]
        );
        assert!(n_at[399] < 50, "still below N after 400 of 2000 draws");
    }

    #[test]
    fn refuses_impossible_samples() {
        let mut out = [0usize; 5];
        assert!(!Sampler::new(Sampling::PROSAC, 4, 5, 0).draw(&mut out));
        assert!(!Sampler::new(Sampling::Uniform, 4, 5, 0).draw(&mut out));
        assert!(!Sampler::new(Sampling::PROSAC, 10, 5, 0).draw(&mut out[..4]));
    }

    #[test]
    fn same_seed_same_samples() {
        let mut a = Sampler::new(Sampling::PROSAC, 100, 5, 42);
        let mut b = Sampler::new(Sampling::PROSAC, 100, 5, 42);
        let (mut x, mut y) = ([0usize; 5], [0usize; 5]);
        for _ in 0..500 {
            assert!(a.draw(&mut x) && b.draw(&mut y));
            assert_eq!(x, y);
        }
    }
}
