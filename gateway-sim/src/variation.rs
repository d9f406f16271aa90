//! Physics that differ from the training simulator, each selectable, and a
//! seeded draw of all of them as a real lab would vary.
//!
//! `switchpush-core` trains in a quasi-static world with a uniform support
//! pressure, one table friction, the registered CoM, an exact pusher and
//! (optionally) Gaussian pose noise. A real cell differs in all of these;
//! [`PhysicsVariation`] makes each difference a setting of the rapier world
//! ([`crate::physics`]) and [`Variation`] bundles it with the frictions and
//! the mocap's imperfections so that one seed ([`Variation::draw`]) gives
//! one plausible lab.
//!
//! - **Non-uniform support pressure** ([`PressureGradient`]). On a rigid,
//!   flat prism resting on a flat table, statics puts the centre of the
//!   normal pressure under the CoM whatever its shape, so a "gradient" that
//!   matters for pushing is one in what the support transmits as friction:
//!   the friction-weighted pressure μ(r)·p(r), whose centre (the centre of
//!   friction) the limit surface is built around. The footprint is split
//!   into a grid of small convex supports and each one's table friction is
//!   weighted by `1 + strength · ĝ·(r − c)/R` (ĝ the direction in {B}, c the
//!   CoM, R the footprint's largest distance from it), normalised to an
//!   area-weighted mean of 1 so the overall friction is unchanged. For the
//!   0.1 m square at strength 0.5 that moves the centre of friction by
//!   ≈ 6 mm along ĝ: a push through the CoM then turns the object.
//! - **Friction that varies over the table** ([`FrictionField`]): a plane
//!   wave μ(p) = μ_table · (1 + a · sin(2π k̂·p / λ + φ)), evaluated every
//!   step at each support's contact points in {W}.
//! - **A CoM offset** (`com_offset`, in {B}): the body's centre of mass is
//!   moved from the registered one (inertia kept); the pressure centre
//!   follows it.
//! - **A lagging pusher** ([`PusherDrive::Pd`]): the pusher follows the
//!   reference the cell's command logic produces through
//!   ẍ = k_p (r − x) − k_v ẋ in the plane (integrated kinematically: a
//!   stiff but slow robot, contact forces do not deflect it). At a steady
//!   speed v it lags by k_v/k_p · v; a motion completes only when the
//!   *actual* pusher is within 1 mm of the target and slower than 5 mm/s.
//! - **A frictionless pusher**: `mu_pusher = 0` ([`Variation::frictionless`]).
//! - **Mocap** latency, latency jitter, noise and drops
//!   ([`crate::mocap::MocapConfig`]).

use crate::error::SimError;
use crate::mocap::MocapConfig;
use crate::physics::PhysicsConfig;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// A gradient of the friction-weighted support pressure over the footprint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressureGradient {
    /// Direction ĝ of increasing pressure, an angle in {B} (rad).
    pub direction: f64,
    /// Relative change from the CoM to the footprint's farthest point,
    /// in [0, 1]: the weight is 1 + strength·ĝ·(r − c)/R, so at 1 the far
    /// side opposite ĝ transmits no friction.
    pub strength: f64,
}

/// Table friction as a plane wave over {W}:
/// μ(p) = μ_table · (1 + amplitude · sin(2π k̂·p / wavelength + phase)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrictionField {
    /// Relative amplitude, in [0, 1).
    pub amplitude: f64,
    /// Wavelength (m), in [0.01, 100].
    pub wavelength: f64,
    /// Direction k̂ of the wave, an angle in {W} (rad).
    pub direction: f64,
    /// Phase φ (rad).
    pub phase: f64,
}

impl FrictionField {
    /// The factor multiplying μ_table at (x, y) in {W}.
    pub fn factor(&self, x: f64, y: f64) -> f64 {
        let s = x * self.direction.cos() + y * self.direction.sin();
        1.0 + self.amplitude * (2.0 * PI * s / self.wavelength + self.phase).sin()
    }
}

/// How the pusher follows the reference the command logic produces.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum PusherDrive {
    /// Exactly (a position-controlled stiff robot). The default.
    #[default]
    Kinematic,
    /// Through the PD law ẍ = kp (r − x) − kv ẋ in the plane (the
    /// vertical stays exact). Lag at steady speed v: kv/kp · v.
    Pd { kp: f64, kv: f64 },
}

impl PusherDrive {
    /// The PD drive with natural frequency `omega` (rad/s) and damping
    /// ratio `zeta`: kp = ω², kv = 2ζω.
    pub fn pd_from(omega: f64, zeta: f64) -> PusherDrive {
        PusherDrive::Pd {
            kp: omega * omega,
            kv: 2.0 * zeta * omega,
        }
    }

    /// The steady-speed lag per unit speed (s): kv/kp, 0 if kinematic.
    pub fn lag_time(&self) -> f64 {
        match *self {
            PusherDrive::Kinematic => 0.0,
            PusherDrive::Pd { kp, kv } => kv / kp,
        }
    }
}

/// The physics deviations of a rapier world from the training simulator;
/// the default is none (the world of issue 6).
#[derive(Debug, Clone, PartialEq)]
pub struct PhysicsVariation {
    pub pressure: Option<PressureGradient>,
    pub friction_field: Option<FrictionField>,
    /// The CoM's offset from the registered one, in {B} (m).
    pub com_offset: [f64; 2],
    pub drive: PusherDrive,
    /// Side of the grid the footprint is split into when `pressure` or
    /// `friction_field` is set (m). Default 0.02.
    pub support_cell: f64,
}

impl Default for PhysicsVariation {
    fn default() -> Self {
        PhysicsVariation {
            pressure: None,
            friction_field: None,
            com_offset: [0.0, 0.0],
            drive: PusherDrive::Kinematic,
            support_cell: 0.02,
        }
    }
}

impl PhysicsVariation {
    /// Whether the support is split into a grid with per-support friction.
    pub fn split_support(&self) -> bool {
        self.pressure.is_some() || self.friction_field.is_some()
    }

    /// Checks every field against the physics step `dt`; the error names
    /// it (`physics.variation.<field>`).
    pub fn validate(&self, dt: f64) -> Result<(), SimError> {
        let err = |f: &str, m: String| Err(SimError::config(format!("physics.variation.{f}"), m));
        let in_range = |f: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                err(f, format!("must be in [{lo}, {hi}], got {v}"))
            }
        };
        if let Some(p) = &self.pressure {
            in_range("pressure.strength", p.strength, 0.0, 1.0)?;
            in_range("pressure.direction", p.direction, -100.0, 100.0)?;
        }
        if let Some(f) = &self.friction_field {
            in_range("friction_field.amplitude", f.amplitude, 0.0, 0.99)?;
            in_range("friction_field.wavelength", f.wavelength, 0.01, 100.0)?;
            in_range("friction_field.direction", f.direction, -100.0, 100.0)?;
            in_range("friction_field.phase", f.phase, -100.0, 100.0)?;
        }
        in_range("com_offset", self.com_offset[0], -0.05, 0.05)?;
        in_range("com_offset", self.com_offset[1], -0.05, 0.05)?;
        in_range("support_cell", self.support_cell, 0.005, 1.0)?;
        if let PusherDrive::Pd { kp, kv } = self.drive {
            // Semi-implicit Euler is stable and close to the continuous
            // law only well inside ω·dt < 2; ask for ω·dt ≤ 0.5.
            let kp_max = 0.25 / (dt * dt);
            if !(kp.is_finite() && kp > 0.0 && kp <= kp_max) {
                return err(
                    "drive.kp",
                    format!("must be in (0, {kp_max:.0}] (ω·dt ≤ 0.5 at dt = {dt}), got {kp}"),
                );
            }
            if !(kv.is_finite() && kv > 0.0 && kv * dt <= 1.0) {
                return err(
                    "drive.kv",
                    format!("must be in (0, {:.0}] (kv·dt ≤ 1 at dt = {dt}), got {kv}", 1.0 / dt),
                );
            }
        }
        Ok(())
    }
}

/// The ranges [`Variation::draw`] draws from (uniform unless said).
#[derive(Debug, Clone, PartialEq)]
pub struct VariationRanges {
    pub mu_table: [f64; 2],
    pub mu_pusher: [f64; 2],
    /// CoM offset: uniform over the disk of this radius (m).
    pub com_offset_max: f64,
    /// Pressure gradient strength (direction uniform).
    pub pressure_strength: [f64; 2],
    /// Friction field amplitude (direction, phase uniform).
    pub field_amplitude: [f64; 2],
    pub field_wavelength: [f64; 2],
    /// Probability that the pusher is PD-driven.
    pub pd_probability: f64,
    /// PD natural frequency ω (rad/s) and damping ratio ζ.
    pub pd_omega: [f64; 2],
    pub pd_zeta: [f64; 2],
    /// Mocap noise (fixed): σ on x and y (m) and on θ (rad).
    pub mocap_noise_xy: f64,
    pub mocap_noise_theta: f64,
    pub mocap_latency_s: [f64; 2],
    pub mocap_jitter_s: [f64; 2],
    pub mocap_drop: [f64; 2],
}

impl Default for VariationRanges {
    /// What a real lab sees: μ_table 0.2–0.5, μ_c 0.3–0.9, CoM within
    /// 5 mm, a pressure gradient up to 0.5, table friction ±25 % over
    /// 0.15–0.5 m, a PD pusher half the time (ω 20–50 rad/s, ζ 0.7–1: a
    /// lag of 0.03–0.1 s × v), mocap σ 0.5 mm / 2 mrad, latency 5–20 ms
    /// with up to 5 ms jitter, up to 5 % of samples dropped.
    fn default() -> Self {
        VariationRanges {
            mu_table: [0.2, 0.5],
            mu_pusher: [0.3, 0.9],
            com_offset_max: 0.005,
            pressure_strength: [0.0, 0.5],
            field_amplitude: [0.0, 0.25],
            field_wavelength: [0.15, 0.5],
            pd_probability: 0.5,
            pd_omega: [20.0, 50.0],
            pd_zeta: [0.7, 1.0],
            mocap_noise_xy: 0.0005,
            mocap_noise_theta: 0.002,
            mocap_latency_s: [0.005, 0.020],
            mocap_jitter_s: [0.0, 0.005],
            mocap_drop: [0.0, 0.05],
        }
    }
}

/// One part of a [`Variation`], for [`Variation::only`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VariationPart {
    Friction,
    Pressure,
    Field,
    Com,
    Pd,
    Mocap,
}

impl std::str::FromStr for VariationPart {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s.trim() {
            "friction" => VariationPart::Friction,
            "pressure" => VariationPart::Pressure,
            "field" => VariationPart::Field,
            "com" => VariationPart::Com,
            "pd" => VariationPart::Pd,
            "mocap" => VariationPart::Mocap,
            other => {
                return Err(format!(
                    "{other:?} is not a part of a variation (friction, pressure, field, com, pd, mocap)"
                ));
            }
        })
    }
}

/// One lab: frictions, physics deviations and mocap imperfections.
#[derive(Debug, Clone, PartialEq)]
pub struct Variation {
    /// Object–table friction (before the friction field and pressure weights).
    pub mu_table: f64,
    /// Pusher–object friction μ_c (0: frictionless).
    pub mu_pusher: f64,
    pub physics: PhysicsVariation,
    pub mocap_noise_xy: f64,
    pub mocap_noise_theta: f64,
    pub mocap_latency_s: f64,
    pub mocap_jitter_s: f64,
    pub mocap_drop: f64,
}

impl Default for Variation {
    /// The nominal cell: `PhysicsConfig` and `MocapConfig` defaults.
    fn default() -> Self {
        let p = PhysicsConfig::default();
        let m = MocapConfig::default();
        Variation {
            mu_table: p.mu_table,
            mu_pusher: p.mu_pusher,
            physics: PhysicsVariation::default(),
            mocap_noise_xy: m.noise_xy,
            mocap_noise_theta: m.noise_theta,
            mocap_latency_s: m.latency_s,
            mocap_jitter_s: m.latency_jitter_s,
            mocap_drop: m.drop_probability,
        }
    }
}

fn uniform(rng: &mut ChaCha8Rng, [lo, hi]: [f64; 2]) -> f64 {
    let u: f64 = rng.random();
    lo + (hi - lo) * u
}

impl Variation {
    /// A lab drawn from the default ranges ([`VariationRanges::default`]),
    /// deterministic for `seed`.
    pub fn draw(seed: u64) -> Variation {
        Self::draw_from(seed, &VariationRanges::default())
    }

    /// A lab drawn from `ranges`, deterministic for `seed`: every draw
    /// takes the same 14 numbers from one ChaCha8 stream in a fixed order,
    /// whatever the ranges.
    pub fn draw_from(seed: u64, r: &VariationRanges) -> Variation {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(0x7661_7269); // "vari"
        let mu_table = uniform(&mut rng, r.mu_table);
        let mu_pusher = uniform(&mut rng, r.mu_pusher);
        // Uniform over the disk: radius ∝ √u.
        let com_r = r.com_offset_max * uniform(&mut rng, [0.0, 1.0]).sqrt();
        let com_a = uniform(&mut rng, [-PI, PI]);
        let pressure = PressureGradient {
            strength: uniform(&mut rng, r.pressure_strength),
            direction: uniform(&mut rng, [-PI, PI]),
        };
        let field = FrictionField {
            amplitude: uniform(&mut rng, r.field_amplitude),
            wavelength: uniform(&mut rng, r.field_wavelength),
            direction: uniform(&mut rng, [-PI, PI]),
            phase: uniform(&mut rng, [-PI, PI]),
        };
        let pd_on = uniform(&mut rng, [0.0, 1.0]) < r.pd_probability;
        let omega = uniform(&mut rng, r.pd_omega);
        let zeta = uniform(&mut rng, r.pd_zeta);
        let latency = uniform(&mut rng, r.mocap_latency_s);
        let jitter = uniform(&mut rng, r.mocap_jitter_s);
        let drop = uniform(&mut rng, r.mocap_drop);
        Variation {
            mu_table,
            mu_pusher,
            physics: PhysicsVariation {
                pressure: Some(pressure),
                friction_field: Some(field),
                com_offset: [com_r * com_a.cos(), com_r * com_a.sin()],
                drive: if pd_on {
                    PusherDrive::pd_from(omega, zeta)
                } else {
                    PusherDrive::Kinematic
                },
                ..PhysicsVariation::default()
            },
            mocap_noise_xy: r.mocap_noise_xy,
            mocap_noise_theta: r.mocap_noise_theta,
            mocap_latency_s: latency,
            mocap_jitter_s: jitter,
            mocap_drop: drop,
        }
    }

    /// The same lab with a frictionless pusher (μ_c = 0).
    pub fn frictionless(mut self) -> Variation {
        self.mu_pusher = 0.0;
        self
    }

    /// This lab with only the named parts of it (the rest nominal, as in
    /// [`Variation::default`]), to find which difference a failure needs:
    /// `friction` (μ_table, μ_c), `pressure`, `field`, `com`, `pd`,
    /// `mocap` (latency, jitter, drops; the noise is always kept).
    pub fn only(self, parts: &[VariationPart]) -> Variation {
        let nominal = Variation::default();
        let has = |p: VariationPart| parts.contains(&p);
        Variation {
            mu_table: if has(VariationPart::Friction) {
                self.mu_table
            } else {
                nominal.mu_table
            },
            mu_pusher: if has(VariationPart::Friction) {
                self.mu_pusher
            } else {
                nominal.mu_pusher
            },
            physics: PhysicsVariation {
                pressure: self.physics.pressure.filter(|_| has(VariationPart::Pressure)),
                friction_field: self.physics.friction_field.filter(|_| has(VariationPart::Field)),
                com_offset: if has(VariationPart::Com) {
                    self.physics.com_offset
                } else {
                    [0.0, 0.0]
                },
                drive: if has(VariationPart::Pd) {
                    self.physics.drive
                } else {
                    PusherDrive::Kinematic
                },
                support_cell: self.physics.support_cell,
            },
            mocap_noise_xy: self.mocap_noise_xy,
            mocap_noise_theta: self.mocap_noise_theta,
            mocap_latency_s: if has(VariationPart::Mocap) {
                self.mocap_latency_s
            } else {
                nominal.mocap_latency_s
            },
            mocap_jitter_s: if has(VariationPart::Mocap) {
                self.mocap_jitter_s
            } else {
                nominal.mocap_jitter_s
            },
            mocap_drop: if has(VariationPart::Mocap) {
                self.mocap_drop
            } else {
                nominal.mocap_drop
            },
        }
    }

    /// Writes this lab into a physics and a mocap configuration (the
    /// mocap's rate and seed, and every other physics field, are kept).
    pub fn apply(&self, physics: &mut PhysicsConfig, mocap: &mut MocapConfig) {
        physics.mu_table = self.mu_table;
        physics.mu_pusher = self.mu_pusher;
        physics.variation = self.physics.clone();
        mocap.noise_xy = self.mocap_noise_xy;
        mocap.noise_theta = self.mocap_noise_theta;
        mocap.latency_s = self.mocap_latency_s;
        mocap.latency_jitter_s = self.mocap_jitter_s;
        mocap.drop_probability = self.mocap_drop;
    }

    /// A one-line human summary.
    pub fn summary(&self) -> String {
        let p = &self.physics;
        let mut s = format!("μ_table {:.3}, μ_c {:.3}", self.mu_table, self.mu_pusher);
        if let Some(g) = &p.pressure {
            s += &format!(", pressure gradient {:.2} towards {:.2} rad", g.strength, g.direction);
        }
        if let Some(f) = &p.friction_field {
            s += &format!(
                ", table friction ±{:.0} % (λ {:.2} m, towards {:.2} rad)",
                f.amplitude * 100.0,
                f.wavelength,
                f.direction
            );
        }
        s += &format!(
            ", CoM offset ({:.1}, {:.1}) mm",
            p.com_offset[0] * 1e3,
            p.com_offset[1] * 1e3
        );
        match p.drive {
            PusherDrive::Kinematic => s += ", exact pusher",
            PusherDrive::Pd { kp, kv } => s += &format!(", PD pusher kp {kp:.0} kv {kv:.1} (lag {:.3} s × v)", kv / kp),
        }
        s += &format!(
            ", mocap σ {:.1} mm / {:.1} mrad, latency {:.1} ms + ≤{:.1} ms, drops {:.1} %",
            self.mocap_noise_xy * 1e3,
            self.mocap_noise_theta * 1e3,
            self.mocap_latency_s * 1e3,
            self.mocap_jitter_s * 1e3,
            self.mocap_drop * 100.0
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_deterministic_distinct_and_in_range() {
        let r = VariationRanges::default();
        assert_eq!(Variation::draw(3), Variation::draw(3));
        assert_ne!(Variation::draw(3), Variation::draw(4));
        let mut pd = 0;
        let mut com_max: f64 = 0.0;
        for seed in 0..400 {
            let v = Variation::draw(seed);
            let inside = |x: f64, [lo, hi]: [f64; 2]| (lo..=hi).contains(&x);
            assert!(inside(v.mu_table, r.mu_table), "{seed}: μ_table {}", v.mu_table);
            assert!(inside(v.mu_pusher, r.mu_pusher), "{seed}: μ_c {}", v.mu_pusher);
            let com = v.physics.com_offset[0].hypot(v.physics.com_offset[1]);
            assert!(com <= 0.005 + 1e-12, "{seed}: CoM {com}");
            com_max = com_max.max(com);
            let g = v.physics.pressure.expect("a gradient");
            assert!(inside(g.strength, r.pressure_strength));
            let f = v.physics.friction_field.expect("a field");
            assert!(inside(f.amplitude, r.field_amplitude) && inside(f.wavelength, r.field_wavelength));
            if let PusherDrive::Pd { kp, kv } = v.physics.drive {
                pd += 1;
                let lag = kv / kp;
                assert!((0.028 - 1e-9..=0.1 + 1e-9).contains(&lag), "{seed}: lag {lag}");
            }
            assert_eq!((v.mocap_noise_xy, v.mocap_noise_theta), (0.0005, 0.002));
            assert!(inside(v.mocap_latency_s, r.mocap_latency_s));
            assert!(inside(v.mocap_jitter_s, r.mocap_jitter_s));
            assert!(inside(v.mocap_drop, r.mocap_drop));
            v.physics.validate(1.0 / 480.0).unwrap();
        }
        // Both drives occur, and offsets reach near the limit.
        assert!((150..250).contains(&pd), "{pd} PD pushers in 400");
        assert!(com_max > 0.0045, "largest CoM offset {com_max}");
    }

    #[test]
    fn apply_writes_every_field_and_frictionless_zeroes_mu_c() {
        let v = Variation::draw(11).frictionless();
        let (mut p, mut m) = (PhysicsConfig::default(), MocapConfig::default());
        v.apply(&mut p, &mut m);
        assert_eq!((p.mu_table, p.mu_pusher), (v.mu_table, 0.0));
        assert_eq!(p.variation, v.physics);
        assert_eq!(m.latency_s, v.mocap_latency_s);
        assert_eq!(m.latency_jitter_s, v.mocap_jitter_s);
        assert_eq!(m.drop_probability, v.mocap_drop);
        assert_eq!(m.rate_hz, 120.0);
        p.validate().unwrap();
        m.validate().unwrap();
    }

    #[test]
    fn bad_variations_name_the_field() {
        let dt = 1.0 / 480.0;
        let mut v = PhysicsVariation {
            pressure: Some(PressureGradient {
                direction: 0.0,
                strength: 1.5,
            }),
            ..Default::default()
        };
        let e = v.validate(dt).unwrap_err().to_string();
        assert!(e.starts_with("physics.variation.pressure.strength:"), "{e}");
        v.pressure = None;
        v.drive = PusherDrive::Pd { kp: 1e6, kv: 10.0 };
        let e = v.validate(dt).unwrap_err().to_string();
        assert!(e.starts_with("physics.variation.drive.kp:"), "{e}");
        v.drive = PusherDrive::Pd {
            kp: 400.0,
            kv: f64::NAN,
        };
        let e = v.validate(dt).unwrap_err().to_string();
        assert!(e.starts_with("physics.variation.drive.kv:"), "{e}");
        v.drive = PusherDrive::Kinematic;
        v.com_offset = [0.1, 0.0];
        let e = v.validate(dt).unwrap_err().to_string();
        assert!(e.starts_with("physics.variation.com_offset:"), "{e}");
    }

    #[test]
    fn the_friction_field_is_a_plane_wave() {
        let f = FrictionField {
            amplitude: 0.5,
            wavelength: 0.4,
            direction: 0.0,
            phase: 0.0,
        };
        assert!((f.factor(0.1, 0.3) - 1.5).abs() < 1e-12);
        assert!((f.factor(-0.1, -0.2) - 0.5).abs() < 1e-12);
        assert!((f.factor(0.0, 0.17) - 1.0).abs() < 1e-12);
    }
}
