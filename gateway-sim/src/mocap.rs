//! The simulated motion-capture system: samples of the true pose with
//! seeded Gaussian noise, a latency with random jitter, and random
//! dropouts.

use crate::error::SimError;
use crate::msg::MocapSample;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::collections::VecDeque;
use switchpush_core::wrap_angle;

/// How the simulated mocap measures the object.
#[derive(Debug, Clone, PartialEq)]
pub struct MocapConfig {
    /// Samples per second (Hz). Default 120. At most the physics rate.
    pub rate_hz: f64,
    /// Standard deviation of the Gaussian noise on x and on y (m). Default 0.
    pub noise_xy: f64,
    /// Standard deviation of the Gaussian noise on θ (rad). Default 0.
    pub noise_theta: f64,
    /// Delay between a measurement and its publication (s). Default 0.
    /// The sample's stamp is the time of the measurement.
    pub latency_s: f64,
    /// Extra delay of each sample, uniform in [0, latency_jitter_s] (s).
    /// Default 0. Samples keep their order (one stream, as over one
    /// network link): a sample is never published before the one
    /// measured before it.
    pub latency_jitter_s: f64,
    /// Probability that a sample is dropped (its seq is skipped). Default 0.
    pub drop_probability: f64,
    /// Seed of the noise and dropout stream (ChaCha8). Default 0.
    pub seed: u64,
}

impl Default for MocapConfig {
    fn default() -> Self {
        MocapConfig {
            rate_hz: 120.0,
            noise_xy: 0.0,
            noise_theta: 0.0,
            latency_s: 0.0,
            latency_jitter_s: 0.0,
            drop_probability: 0.0,
            seed: 0,
        }
    }
}

impl MocapConfig {
    /// Checks every field; the error names it (`mocap.<field>`).
    pub fn validate(&self) -> Result<(), SimError> {
        let check = |f: &str, v: f64, ok: bool, range: &str| {
            if v.is_finite() && ok {
                Ok(())
            } else {
                Err(SimError::config(
                    format!("mocap.{f}"),
                    format!("must be {range}, got {v}"),
                ))
            }
        };
        check(
            "rate_hz",
            self.rate_hz,
            self.rate_hz > 0.0 && self.rate_hz <= 2000.0,
            "in (0, 2000]",
        )?;
        check(
            "noise_xy",
            self.noise_xy,
            (0.0..=0.1).contains(&self.noise_xy),
            "in [0, 0.1]",
        )?;
        check(
            "noise_theta",
            self.noise_theta,
            (0.0..=1.0).contains(&self.noise_theta),
            "in [0, 1]",
        )?;
        check(
            "latency_s",
            self.latency_s,
            (0.0..=1.0).contains(&self.latency_s),
            "in [0, 1]",
        )?;
        check(
            "latency_jitter_s",
            self.latency_jitter_s,
            (0.0..=1.0).contains(&self.latency_jitter_s),
            "in [0, 1]",
        )?;
        check(
            "drop_probability",
            self.drop_probability,
            (0.0..1.0).contains(&self.drop_probability),
            "in [0, 1)",
        )
    }
}

/// A mocap stream: measures, delays, drops. Deterministic for a seed: the
/// k-th measurement after (re)seeding draws the same four random numbers
/// (drop, x, y, θ), whatever the parameters, and its jitter comes from a
/// second stream of the same seed (so adding jitter changes no noise).
#[derive(Debug, Clone)]
pub struct MocapModel {
    config: MocapConfig,
    rng: ChaCha8Rng,
    jitter_rng: ChaCha8Rng,
    seq: u64,
    pending: VecDeque<(f64, MocapSample)>,
    dropped: u64,
}

/// The jitter's stream: the same seed, another ChaCha8 stream.
fn jitter_stream(seed: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(1);
    r
}

impl MocapModel {
    pub fn new(config: &MocapConfig) -> MocapModel {
        MocapModel {
            config: config.clone(),
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            jitter_rng: jitter_stream(config.seed),
            seq: 0,
            pending: VecDeque::new(),
            dropped: 0,
        }
    }

    /// Restarts the noise stream from `seed` and forgets samples not yet
    /// published (they showed the world before a reset). Seq numbers go
    /// on increasing.
    pub fn reseed(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        self.jitter_rng = jitter_stream(seed);
        self.pending.clear();
    }

    /// Measures the true pose at time `stamp`: the sample is queued for
    /// publication at `stamp + latency + jitter` (not before the sample
    /// queued before it), or dropped.
    pub fn measure(&mut self, truth: [f64; 3], stamp: f64) {
        self.seq += 1;
        let u: f64 = self.rng.random();
        let n: [f64; 3] = std::array::from_fn(|_| StandardNormal.sample(&mut self.rng));
        let j: f64 = self.jitter_rng.random();
        if u < self.config.drop_probability {
            self.dropped += 1;
            return;
        }
        let c = &self.config;
        let sample = MocapSample {
            seq: self.seq,
            stamp,
            x: truth[0] + c.noise_xy * n[0],
            y: truth[1] + c.noise_xy * n[1],
            theta: wrap_angle(truth[2] + c.noise_theta * n[2]),
            quality: Some(1.0),
        };
        let due = stamp + c.latency_s + c.latency_jitter_s * j;
        let due = self.pending.back().map_or(due, |(d, _)| due.max(*d));
        self.pending.push_back((due, sample));
    }

    /// The next queued sample due for publication at time `now`.
    pub fn pop_due(&mut self, now: f64) -> Option<MocapSample> {
        if self.pending.front().is_some_and(|(due, _)| *due <= now + 1e-9) {
            self.pending.pop_front().map(|(_, s)| s)
        } else {
            None
        }
    }

    /// Samples measured so far (the last seq).
    pub fn measured(&self) -> u64 {
        self.seq
    }

    /// Samples dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(config: &MocapConfig, n: usize) -> Vec<MocapSample> {
        let mut m = MocapModel::new(config);
        let mut out = Vec::new();
        for k in 0..n {
            let t = k as f64 / config.rate_hz;
            m.measure([0.1, -0.2, 3.135], t);
            while let Some(s) = m.pop_due(t) {
                out.push(s);
            }
        }
        out
    }

    #[test]
    fn noise_is_deterministic_for_a_seed_and_has_the_configured_spread() {
        let c = MocapConfig {
            noise_xy: 0.001,
            noise_theta: 0.01,
            seed: 7,
            ..Default::default()
        };
        let a = run(&c, 2000);
        assert_eq!(a, run(&c, 2000));
        let b = run(&MocapConfig { seed: 8, ..c.clone() }, 2000);
        assert_ne!(a, b);
        let sd = (a.iter().map(|s| (s.x - 0.1).powi(2)).sum::<f64>() / a.len() as f64).sqrt();
        assert!((sd - 0.001).abs() < 0.0001, "x noise sd {sd}");
        // θ near π wraps into (−π, π].
        assert!(
            a.iter()
                .all(|s| s.theta > -std::f64::consts::PI && s.theta <= std::f64::consts::PI)
        );
        assert!(a.iter().any(|s| s.theta < 0.0));
    }

    #[test]
    fn latency_delays_publication_and_drops_leave_gaps() {
        let c = MocapConfig {
            latency_s: 0.05,
            drop_probability: 0.25,
            seed: 1,
            ..Default::default()
        };
        let mut m = MocapModel::new(&c);
        m.measure([0.0; 3], 0.0);
        m.measure([0.0; 3], 0.01);
        assert!(m.pop_due(0.04).is_none());
        let s = run(&c, 1200);
        let gaps = s.windows(2).filter(|w| w[1].seq > w[0].seq + 1).count();
        let lost = 1200 - s.len();
        assert!((200..400).contains(&lost), "lost {lost}");
        assert!(gaps > 100, "{gaps} gaps");
        assert!(s.windows(2).all(|w| w[1].seq > w[0].seq));
    }

    #[test]
    fn jitter_spreads_the_delay_keeps_the_order_and_changes_no_noise() {
        let base = MocapConfig {
            latency_s: 0.01,
            noise_xy: 0.001,
            seed: 3,
            ..Default::default()
        };
        let jittery = MocapConfig {
            latency_jitter_s: 0.01,
            ..base.clone()
        };
        // Publication delay of each sample, polled at 1 ms.
        let delays = |c: &MocapConfig| {
            let mut m = MocapModel::new(c);
            let mut out = Vec::new();
            for k in 0..6000 {
                let t = k as f64 * 0.001;
                if k % 8 == 0 {
                    m.measure([0.0; 3], t);
                }
                while let Some(s) = m.pop_due(t) {
                    out.push((s, t - s.stamp));
                }
            }
            out
        };
        let a = delays(&base);
        let b = delays(&jittery);
        // The last few jittered samples may still be queued at the end.
        assert!(
            a.len() >= b.len() && a.len() <= b.len() + 2,
            "{} vs {}",
            a.len(),
            b.len()
        );
        // Same noise, same order.
        assert!(a.iter().zip(&b).all(|(x, y)| x.0 == y.0));
        assert!(a.iter().all(|(_, d)| (d - 0.01).abs() < 1.5e-3));
        let ds: Vec<f64> = b.iter().map(|(_, d)| *d).collect();
        let lo = ds.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = ds.iter().cloned().fold(0.0, f64::max);
        let mean = ds.iter().sum::<f64>() / ds.len() as f64;
        assert!((0.01 - 1e-9..0.0115).contains(&lo), "min delay {lo}");
        assert!(hi > 0.0185 && hi < 0.0215, "max delay {hi}");
        assert!((mean - 0.0155).abs() < 0.0015, "mean delay {mean}");
    }
}
