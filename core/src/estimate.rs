//! On-line estimation of the model parameters that matter to the MPC and the
//! greedy look-ahead — the limit-surface ratio `h` (eq. 1), the contact
//! friction `μ_c` and, optionally, the CoM offset — from the pushes the
//! controller observes (issue 10, "the controller adapts").
//!
//! ## The relation used for `h`
//! Under the ellipsoidal limit surface about the CoM, a contact force `f`
//! applied at `c` (in {B}, relative to the CoM) moves the object with the body
//! twist `V = k (f_x, f_y, (c × f)/h²)`, `k > 0`
//! ([`LimitSurface::twist_from_force`]). Eliminating the unknown force,
//!
//! ```text
//!   c × v = h² ω,          v = (V_x, V_y) the CoM velocity in {B}, ω = V_z,
//! ```
//!
//! which holds whatever the contact does — sticking (then `V = B(c, h) u`,
//! eq. 1, whose rows satisfy it identically) or sliding (the force is on a
//! friction-cone edge, but still applied at `c`). It is linear in `h²`, so
//! `h²` is fitted by weighted recursive least squares with a Gaussian prior
//! at the nominal value: `y = c × v` against the regressor `x = ω`, each
//! observation weighted by the inverse variance of its residual under the
//! configured pose noise, `σ²_r = |c|² σ_v² + h⁴ σ_ω²`. The reported `h` is
//! clamped to [`EstimatorConfig::h_bounds`] × nominal.
//!
//! When the contact clearly sticks (the pusher's slip in {B} within one σ of
//! zero, and the push well inside the motion cone of the current estimates)
//! eq. 1 adds `c × u = (h² + |c|²) ω`, `u` the pusher displacement in {B}:
//! its only noise is ω's, since the pusher's own position is precise, so it
//! carries about ten times the information of the relation above.
//!
//! With the CoM at `δ` from the nominal one (in {B}), `c` and `v` are taken
//! about the nominal CoM and the relation becomes
//! `c × v = ω (h² + |δ|²) + δ_x (v_y − ω c_x) + δ_y (−v_x − ω c_y)`, still
//! linear, in `(h² + |δ|², δ_x, δ_y)`. So the CoM offset *is* identifiable —
//! from pushes at several points or in several directions (a push whose line
//! passes through the true CoM translates the object, which fixes one
//! component of `δ`) — and [`EstimatorConfig::estimate_com`] fits it jointly.
//! It is off by default: its regressors are the object's velocity (a few mm
//! per step against 0.7 mm of noise), so it needs tens of pushes from
//! different points, and while it is uncertain it also widens `h`'s error.
//!
//! ## The relation used for `μ_c`
//! The CoM velocity is parallel to the contact force, so the force's angle
//! from the inward normal, `α = atan2(v·t, v·n)`, is observed directly. A
//! sticking contact has `|α| ≤ atan μ_c`; a sliding one has `α` on the cone
//! edge on the side of the slip, `α = ±atan μ_c`. Sliding is seen in the
//! pusher's position relative to the object: it stays put in {B} when the
//! contact sticks and moves along the edge when it slides. Sliding
//! observations are averaged (signed by the slip, so noise does not bias the
//! mean away from zero on a frictionless pusher) into the friction angle
//! `β = atan μ_c`, with a prior at the nominal; every observation also gives
//! a lower bound `|α| − k σ_α` on `β`.
//!
//! ## What is rejected
//! An observation is rejected, and changes nothing, when an input is not
//! finite, when the pusher barely moved ([`EstimatorConfig::min_pusher_travel`]),
//! when it moved away from the contact (separation), when the object's
//! motion is within [`EstimatorConfig::min_motion_sigmas`] of the pose noise
//! (the pusher moved but the object did not: separation or noise), or when
//! the object turned by more than [`EstimatorConfig::max_rotation`] (too
//! long an interval for the constant-twist model).
//!
//! The estimator is pure (no clock, no randomness): the same observations in
//! the same order give the same estimates, bit for bit.

use crate::geometry::{Pose, cross, perp, wrap_angle};
use crate::limit_surface::LimitSurface;
use crate::motion_cone::MotionCone;
use nalgebra::{Matrix3, Point2, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A bad estimator configuration or nominal value; names the field.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum EstimateError {
    #[error("{field}: {message}")]
    BadConfig { field: &'static str, message: String },
}

fn bad(field: &'static str, message: impl Into<String>) -> EstimateError {
    EstimateError::BadConfig {
        field,
        message: message.into(),
    }
}

/// Settings of a [`ParamEstimator`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EstimatorConfig {
    /// Standard deviation of a measured pose's x and y (m).
    pub sigma_xy: f64,
    /// Standard deviation of a measured pose's θ (rad).
    pub sigma_theta: f64,
    /// The reported `h` stays within `[lo, hi]` × nominal.
    pub h_bounds: [f64; 2],
    /// Prior standard deviation of `h²`, relative to the nominal `h²`.
    pub h2_prior_rel: f64,
    /// Prior standard deviation of the friction angle `atan μ_c` (rad).
    pub friction_angle_prior: f64,
    /// The reported `μ_c` stays within `[lo, hi]`.
    pub mu_bounds: [f64; 2],
    /// Pusher travel below which an observation is rejected (m).
    pub min_pusher_travel: f64,
    /// The object's motion must exceed this many standard deviations of
    /// the pose noise to be used.
    pub min_motion_sigmas: f64,
    /// The pusher's slip along the edge must exceed this many standard
    /// deviations to count as sliding; also the margin of the lower bound
    /// on the friction angle.
    pub slip_sigmas: f64,
    /// Friction-angle observations noisier than this (rad, one σ) are not
    /// used for `μ_c`.
    pub max_angle_sigma: f64,
    /// Observations turning the object by more than this (rad) are rejected.
    pub max_rotation: f64,
    /// Fit the CoM offset jointly with `h` (see the module notes).
    pub estimate_com: bool,
    /// Prior standard deviation of each CoM-offset component (m).
    pub com_prior: f64,
    /// The reported CoM offset is at most this long (m).
    pub com_max_offset: f64,
}

impl Default for EstimatorConfig {
    /// The paper's lifting cell's mocap (0.5 mm / 2 mrad).
    fn default() -> Self {
        EstimatorConfig {
            sigma_xy: 5e-4,
            sigma_theta: 2e-3,
            h_bounds: [0.3, 3.0],
            h2_prior_rel: 1.0,
            friction_angle_prior: 0.3,
            mu_bounds: [0.0, 2.0],
            min_pusher_travel: 1e-3,
            min_motion_sigmas: 4.0,
            slip_sigmas: 3.0,
            max_angle_sigma: 0.35,
            max_rotation: 0.5,
            estimate_com: false,
            com_prior: 5e-3,
            com_max_offset: 0.02,
        }
    }
}

impl EstimatorConfig {
    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), EstimateError> {
        let positive = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(field, format!("must be finite and positive, got {v}")))
            }
        };
        let non_negative = |field: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(bad(field, format!("must be finite and not negative, got {v}")))
            }
        };
        non_negative("sigma_xy", self.sigma_xy)?;
        non_negative("sigma_theta", self.sigma_theta)?;
        let [lo, hi] = self.h_bounds;
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= 1.0 && hi >= 1.0) {
            return Err(bad("h_bounds", format!("need 0 < low <= 1 <= high, got [{lo}, {hi}]")));
        }
        positive("h2_prior_rel", self.h2_prior_rel)?;
        positive("friction_angle_prior", self.friction_angle_prior)?;
        let [lo, hi] = self.mu_bounds;
        if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && lo <= hi && hi <= 10.0) {
            return Err(bad(
                "mu_bounds",
                format!("need 0 <= low <= high <= 10, got [{lo}, {hi}]"),
            ));
        }
        non_negative("min_pusher_travel", self.min_pusher_travel)?;
        non_negative("min_motion_sigmas", self.min_motion_sigmas)?;
        non_negative("slip_sigmas", self.slip_sigmas)?;
        positive("max_angle_sigma", self.max_angle_sigma)?;
        positive("max_rotation", self.max_rotation)?;
        positive("com_prior", self.com_prior)?;
        non_negative("com_max_offset", self.com_max_offset)?;
        Ok(())
    }
}

/// One observed push: the pusher moved from `pusher_before` to
/// `pusher_after` while touching the object at `contact_body`, and the
/// object's measured pose went from `pose_before` to `pose_after`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PushObservation {
    /// The contact point at the start, in {B}, relative to the nominal CoM
    /// (the `c` that [`crate::mpc::MpcController::new`] receives).
    pub contact_body: Vector2<f64>,
    /// Unit inward normal at the contact, in {B} (normalised here).
    pub normal_body: Vector2<f64>,
    /// Measured pose of {B} in {W} before the push.
    pub pose_before: Pose,
    /// Measured pose of {B} in {W} after the push.
    pub pose_after: Pose,
    /// Pusher disk centre in {W} before the push.
    pub pusher_before: Point2<f64>,
    /// Pusher disk centre in {W} after the push (the actual position, not
    /// the commanded one).
    pub pusher_after: Point2<f64>,
    /// The nominal CoM in {B} (the registered object's).
    pub com_body: Point2<f64>,
}

impl PushObservation {
    /// The contact point, relative to the CoM `com_body` in {B}, of a disk
    /// pusher of `radius` centred at `pusher` (in {W}) touching a flat edge
    /// with inward normal `normal_body`, with the object at `pose`. Use it
    /// for [`PushObservation::contact_body`] once a contact has slid away
    /// from its push point; while it sticks, the push point itself is the
    /// better value (it carries no measurement noise).
    pub fn contact_at(
        pose: &Pose,
        pusher: Point2<f64>,
        radius: f64,
        normal_body: Vector2<f64>,
        com_body: Point2<f64>,
    ) -> Vector2<f64> {
        let n = normal_body.try_normalize(1e-12).unwrap_or_else(Vector2::zeros);
        pose.to_body(pusher) + n * radius - com_body
    }
}

/// Why an observation was not used.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum RejectReason {
    #[error("{field}: not finite")]
    NonFinite { field: &'static str },
    #[error("normal_body: must be a non-zero vector")]
    ZeroNormal,
    #[error("the pusher moved {travel_m:.5} m, below the minimum {min_m} m")]
    PusherStill { travel_m: f64, min_m: f64 },
    #[error("separation: the pusher moved away from the contact")]
    Separating,
    #[error("the object did not move measurably ({sigmas:.1} σ of the pose noise, need {min:.1})")]
    ObjectStill { sigmas: f64, min: f64 },
    #[error("the object turned {rotation_rad:.3} rad, more than {max_rad} rad in one observation")]
    TooLong { rotation_rad: f64, max_rad: f64 },
}

/// What [`ParamEstimator::observe`] did with an observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Observed {
    /// Used for `h` (and the CoM offset when enabled).
    Accepted {
        /// The contact slid measurably.
        sliding: bool,
        /// The observation also updated the `μ_c` estimate (a sliding one
        /// as an edge sample, any as a lower bound).
        friction: FrictionUse,
    },
    /// Not used; the estimates are unchanged.
    Rejected(RejectReason),
}

/// How an accepted observation informed `μ_c`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrictionUse {
    /// A sliding sample of the friction-cone edge.
    Edge,
    /// Only a lower bound (sticking, or too noisy to be an edge sample).
    Bound,
    /// Not at all (force direction too noisy or not into the object).
    None,
}

/// Recursive estimator of `h`, `μ_c` and (optionally) the CoM offset.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamEstimator {
    config: EstimatorConfig,
    nominal_h: f64,
    nominal_mu: f64,
    /// Posterior information matrix of `(a, δ_x, δ_y)`, `a = h² + |δ|²`,
    /// prior included.
    info: Matrix3<f64>,
    /// Posterior information vector (`info · mean`).
    eta: Vector3<f64>,
    /// Information and information-weighted sum of the friction angle,
    /// prior included.
    beta_info: f64,
    beta_eta: f64,
    /// Largest lower bound on the friction angle seen (rad).
    beta_lower: f64,
    samples: usize,
    slides: usize,
    rejected: usize,
}

impl ParamEstimator {
    /// An estimator starting at the nominal limit surface and friction.
    pub fn new(nominal: LimitSurface, mu_c: f64, config: EstimatorConfig) -> Result<Self, EstimateError> {
        config.validate()?;
        if !(nominal.h.is_finite() && nominal.h > 0.0) {
            return Err(bad(
                "nominal.h",
                format!("must be finite and positive, got {}", nominal.h),
            ));
        }
        if !(mu_c.is_finite() && (0.0..=10.0).contains(&mu_c)) {
            return Err(bad("mu_c", format!("must be finite and in [0, 10], got {mu_c}")));
        }
        let a0 = nominal.h * nominal.h;
        let sa = config.h2_prior_rel * a0;
        let sd = config.com_prior;
        let info = Matrix3::from_diagonal(&Vector3::new(1.0 / (sa * sa), 1.0 / (sd * sd), 1.0 / (sd * sd)));
        let eta = info * Vector3::new(a0, 0.0, 0.0);
        let beta_info = 1.0 / (config.friction_angle_prior * config.friction_angle_prior);
        Ok(ParamEstimator {
            config,
            nominal_h: nominal.h,
            nominal_mu: mu_c,
            info,
            eta,
            beta_info,
            beta_eta: beta_info * mu_c.atan(),
            beta_lower: 0.0,
            samples: 0,
            slides: 0,
            rejected: 0,
        })
    }

    pub fn config(&self) -> &EstimatorConfig {
        &self.config
    }

    /// The nominal `h` this estimator started from (m).
    pub fn nominal_h(&self) -> f64 {
        self.nominal_h
    }

    /// The nominal `μ_c` this estimator started from.
    pub fn nominal_mu_c(&self) -> f64 {
        self.nominal_mu
    }

    /// Posterior mean of `(a, δ_x, δ_y)`; `δ = 0` unless the CoM is fitted.
    fn mean(&self) -> Vector3<f64> {
        if self.config.estimate_com
            && let Some(inv) = self.info.try_inverse()
        {
            let m = inv * self.eta;
            if m.iter().all(|v| v.is_finite()) {
                return m;
            }
        }
        Vector3::new(self.eta.x / self.info[(0, 0)], 0.0, 0.0)
    }

    /// The CoM offset estimate in {B}, from the nominal CoM (m); zero
    /// unless [`EstimatorConfig::estimate_com`].
    pub fn com_offset(&self) -> Vector2<f64> {
        let m = self.mean();
        let d = Vector2::new(m.y, m.z);
        let max = self.config.com_max_offset;
        if d.norm() > max { d * (max / d.norm()) } else { d }
    }

    /// The estimated limit-surface ratio `h` (m), within the bounds.
    pub fn h(&self) -> f64 {
        let a = self.mean().x - self.com_offset().norm_squared();
        let [lo, hi] = self.config.h_bounds;
        let (lo, hi) = (lo * self.nominal_h, hi * self.nominal_h);
        a.max(lo * lo).sqrt().clamp(lo, hi)
    }

    /// Posterior standard deviation of `h` (m), to first order
    /// (`σ_h = σ_{h²} / 2h`); the nominal's prior spread before any sample.
    pub fn h_std(&self) -> f64 {
        let var_a = if self.config.estimate_com {
            self.info
                .try_inverse()
                .map_or(1.0 / self.info[(0, 0)], |inv| inv[(0, 0)])
        } else {
            1.0 / self.info[(0, 0)]
        };
        var_a.max(0.0).sqrt() / (2.0 * self.h())
    }

    /// Whether `h` is known to within `rel` (one σ, relative).
    pub fn h_trusted(&self, rel: f64) -> bool {
        self.h_std() <= rel * self.h()
    }

    /// The nominal limit surface with the estimated `h`.
    pub fn limit_surface(&self) -> LimitSurface {
        LimitSurface::with_h(self.h())
    }

    /// The estimated contact friction `μ_c`, within the bounds and at least
    /// the largest lower bound observed.
    pub fn mu_c(&self) -> f64 {
        let [lo, hi] = self.config.mu_bounds;
        let beta = (self.beta_eta / self.beta_info).max(self.beta_lower);
        beta.clamp(lo.atan(), hi.atan()).tan()
    }

    /// Posterior standard deviation of `μ_c`, from that of the friction
    /// angle (`σ_μ = (1 + μ²) σ_β`).
    pub fn mu_std(&self) -> f64 {
        let mu = self.mu_c();
        (1.0 + mu * mu) / self.beta_info.sqrt()
    }

    /// Accepted observations.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Accepted observations in which the contact slid (edge samples of μ_c).
    pub fn slides(&self) -> usize {
        self.slides
    }

    /// Rejected observations.
    pub fn rejected(&self) -> usize {
        self.rejected
    }

    /// Uses one observation, or says why not (and then changes nothing but
    /// the rejection count).
    pub fn observe(&mut self, obs: &PushObservation) -> Observed {
        match self.analyse(obs) {
            Ok(a) => self.update(&a),
            Err(reason) => {
                self.rejected += 1;
                Observed::Rejected(reason)
            }
        }
    }

    fn analyse(&self, obs: &PushObservation) -> Result<Analysis, RejectReason> {
        check_inputs(obs)?;
        let cfg = &self.config;
        let n_norm = obs.normal_body.norm();
        if n_norm < 1e-12 {
            return Err(RejectReason::ZeroNormal);
        }
        let n = obs.normal_body / n_norm;
        let t = perp(n);
        let d_pusher = obs.pusher_after - obs.pusher_before;
        let travel = d_pusher.norm();
        if travel < cfg.min_pusher_travel {
            return Err(RejectReason::PusherStill {
                travel_m: travel,
                min_m: cfg.min_pusher_travel,
            });
        }
        let (p0, p1) = (obs.pose_before, obs.pose_after);
        let omega = wrap_angle(p1.theta - p0.theta);
        let mid = Pose::new(p0.x, p0.y, p0.theta + 0.5 * omega);
        if mid.vec_to_body(d_pusher).dot(&n) <= 0.0 {
            return Err(RejectReason::Separating);
        }
        if omega.abs() > cfg.max_rotation {
            return Err(RejectReason::TooLong {
                rotation_rad: omega.abs(),
                max_rad: cfg.max_rotation,
            });
        }
        // The nominal CoM's displacement in {B} at the start, turned into
        // the constant body twist that produces it (the SE(2) logarithm).
        let g0 = p0.to_world(obs.com_body);
        let g1 = p1.to_world(obs.com_body);
        let v = twist_velocity(p0.vec_to_body(g1 - g0), omega);
        // Noise of the CoM velocity (per axis) and of ω, from two poses.
        let s_xy2 = cfg.sigma_xy * cfg.sigma_xy;
        let s_th2 = cfg.sigma_theta * cfg.sigma_theta;
        let var_v = 2.0 * (s_xy2 + obs.com_body.coords.norm_squared() * s_th2);
        let var_w = 2.0 * s_th2;
        let z2 = if var_v > 0.0 && var_w > 0.0 {
            v.norm_squared() / var_v + omega * omega / var_w
        } else {
            f64::INFINITY
        };
        if z2 < cfg.min_motion_sigmas * cfg.min_motion_sigmas {
            return Err(RejectReason::ObjectStill {
                sigmas: z2.sqrt(),
                min: cfg.min_motion_sigmas,
            });
        }
        // The pusher's motion relative to the object, in {B}: zero when
        // sticking, along the edge when sliding.
        let q0 = p0.to_body(obs.pusher_before);
        let q1 = p1.to_body(obs.pusher_after);
        let slip = (q1 - q0).dot(&t);
        let var_q = 2.0 * s_xy2 + (q0.coords.norm_squared() + q1.coords.norm_squared()) * s_th2;
        let sliding = slip.abs() > cfg.slip_sigmas * var_q.sqrt() && slip != 0.0;
        // The contact moves along the edge by the slip (a sliding contact
        // by millimetres, a sticking one only by noise): use its midpoint.
        // Even a slip too small to be called sliding biases `c × v` if
        // ignored, while the noise this adds is small beside `|c| σ_v`.
        let c = obs.contact_body + t * (0.5 * slip);
        let var_c = 0.25 * var_q;
        // Clearly sticking (slip within one σ, on the tangent and the
        // normal): the contact point moved with the pusher.
        let slip_n = (q1 - q0).dot(&n);
        let sticking = slip.abs() <= var_q.sqrt() && slip_n.abs() <= var_q.sqrt();
        Ok(Analysis {
            c,
            n,
            v,
            u: mid.vec_to_body(d_pusher),
            sticking,
            omega,
            var_v,
            var_w,
            var_c,
            sliding,
            slip,
        })
    }

    fn update(&mut self, a: &Analysis) -> Observed {
        let Analysis { c, n, v, omega, .. } = *a;
        let mean = self.mean();
        // h: c × v = a ω + δ_x (v_y − ω c_x) + δ_y (−v_x − ω c_y).
        let phi = Vector3::new(omega, v.y - omega * c.x, -v.x - omega * c.y);
        let y = cross(c, v);
        let var_r = c.norm_squared() * a.var_v + mean.x * mean.x * a.var_w + v.norm_squared() * a.var_c;
        let w = 1.0 / var_r.max(1e-24);
        self.info += phi * phi.transpose() * w;
        self.eta += phi * (w * y);
        // A slip below the noise is not proof of sticking: a push near the
        // cone edge can slide by less. So also ask that the push be well
        // inside the motion cone of the current estimates.
        let inside = MotionCone::new(c, n, 0.8 * self.mu_c(), LimitSurface::with_h(self.h())).contains(a.u, 0.0);
        if a.sticking && inside && !self.config.estimate_com {
            // Sticking: the contact point moves with the pusher, so eq. 1
            // gives `c × u = (h² + |c|²) ω`, whose only noise is ω's (the
            // pusher's own position is precise): about ten times the
            // information of the relation above.
            let c0 = c - perp(n) * (0.5 * a.slip);
            let ys = cross(c0, a.u) - c0.norm_squared() * omega;
            let k = mean.x + c0.norm_squared();
            let ws = 1.0 / (k * k * a.var_w).max(1e-24);
            self.info[(0, 0)] += ws * omega * omega;
            self.eta.x += ws * omega * ys;
        }
        self.samples += 1;
        // μ_c: the force is parallel to the true CoM's velocity.
        let delta = self.com_offset();
        let f = v + perp(delta) * omega;
        let (fn_, ft) = (f.dot(&n), f.dot(&perp(n)));
        let mut friction = FrictionUse::None;
        if fn_ > 0.0 && f.norm_squared() > 0.0 {
            let alpha = ft.atan2(fn_);
            let sigma = (a.var_v / f.norm_squared()).sqrt();
            if sigma <= self.config.max_angle_sigma {
                friction = FrictionUse::Bound;
                let bound = alpha.abs() - self.config.slip_sigmas * sigma;
                if bound > self.beta_lower {
                    self.beta_lower = bound;
                }
                if a.sliding {
                    // Friction on the object acts along the slip.
                    let signed = alpha * a.slip.signum();
                    let wb = 1.0 / (sigma * sigma).max(1e-12);
                    self.beta_info += wb;
                    self.beta_eta += wb * signed;
                    friction = FrictionUse::Edge;
                }
            }
        }
        if a.sliding {
            self.slides += 1;
        }
        Observed::Accepted {
            sliding: a.sliding,
            friction,
        }
    }
}

/// What one observation says, before it is used.
#[derive(Debug, Clone, Copy)]
struct Analysis {
    /// Contact point relative to the nominal CoM, in {B}.
    c: Vector2<f64>,
    n: Vector2<f64>,
    /// Constant-twist CoM displacement over the observation, in {B}.
    v: Vector2<f64>,
    omega: f64,
    var_v: f64,
    var_w: f64,
    var_c: f64,
    sliding: bool,
    /// Pusher displacement in {B} (m).
    u: Vector2<f64>,
    /// The slip is within noise of zero: treat the contact as sticking.
    sticking: bool,
    /// Pusher slip along the tangent `perp(n)` (m).
    slip: f64,
}

fn check_inputs(obs: &PushObservation) -> Result<(), RejectReason> {
    let fields: [(&'static str, f64); 16] = [
        ("contact_body.x", obs.contact_body.x),
        ("contact_body.y", obs.contact_body.y),
        ("normal_body.x", obs.normal_body.x),
        ("normal_body.y", obs.normal_body.y),
        ("pose_before.x", obs.pose_before.x),
        ("pose_before.y", obs.pose_before.y),
        ("pose_before.theta", obs.pose_before.theta),
        ("pose_after.x", obs.pose_after.x),
        ("pose_after.y", obs.pose_after.y),
        ("pose_after.theta", obs.pose_after.theta),
        ("pusher_before.x", obs.pusher_before.x),
        ("pusher_before.y", obs.pusher_before.y),
        ("pusher_after.x", obs.pusher_after.x),
        ("pusher_after.y", obs.pusher_after.y),
        ("com_body.x", obs.com_body.x),
        ("com_body.y", obs.com_body.y),
    ];
    match fields.iter().find(|(_, v)| !v.is_finite()) {
        Some((field, _)) => Err(RejectReason::NonFinite { field }),
        None => Ok(()),
    }
}

/// The body velocity `(v_x, v_y)` of a constant twist with rotation `w`
/// over unit time that displaces the reference point by `d` (expressed in
/// the starting body frame): the inverse of the SE(2) exponential's
/// translation part `d = [[s, −k], [k, s]] v`, `s = sin w / w`,
/// `k = (1 − cos w) / w`.
fn twist_velocity(d: Vector2<f64>, w: f64) -> Vector2<f64> {
    let (s, k) = if w.abs() < 1e-6 {
        (1.0 - w * w / 6.0, w / 2.0 - w * w * w / 24.0)
    } else {
        (w.sin() / w, 2.0 * (0.5 * w).sin().powi(2) / w)
    };
    let det = s * s + k * k;
    Vector2::new(s * d.x + k * d.y, -k * d.x + s * d.y) / det
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation2;

    #[test]
    fn eq1_satisfies_the_h_relation() {
        // Under sticking the twist is B(c, h) u, and c × v = h² ω exactly.
        let ls = LimitSurface::with_h(0.037);
        for (c, u) in [
            (Vector2::new(0.03, -0.05), Vector2::new(0.002, 0.007)),
            (Vector2::new(-0.06, 0.01), Vector2::new(0.004, -0.001)),
        ] {
            let tw = ls.b_matrix(c) * u;
            let lhs = cross(c, Vector2::new(tw.x, tw.y));
            assert!(
                (lhs - ls.h * ls.h * tw.z).abs() < 1e-16,
                "{lhs} vs {}",
                ls.h * ls.h * tw.z
            );
        }
    }

    /// `sin w / w` and `(1 − cos w) / w`, written without cancellation.
    fn exp_coefficients(w: f64) -> (f64, f64) {
        if w == 0.0 {
            (1.0, 0.0)
        } else {
            (w.sin() / w, 2.0 * (0.5 * w).sin().powi(2) / w)
        }
    }

    #[test]
    fn twist_velocity_inverts_the_exponential() {
        let v = Vector2::new(0.004, -0.007);
        for w in [0.0, 1e-8, 0.05, -0.3] {
            let (s, k) = exp_coefficients(w);
            let d = Vector2::new(s * v.x - k * v.y, k * v.x + s * v.y);
            assert!((twist_velocity(d, w) - v).norm() < 1e-15, "w = {w}");
        }
    }

    fn observation(h: f64, c: Vector2<f64>, u: Vector2<f64>) -> PushObservation {
        // A sticking push of a body whose frame is at its CoM, at θ = 0.3.
        let ls = LimitSurface::with_h(h);
        let tw = ls.b_matrix(c) * u;
        let before = Pose::new(0.01, 0.02, 0.3);
        let (s, k) = exp_coefficients(tw.z);
        let d = Vector2::new(s * tw.x - k * tw.y, k * tw.x + s * tw.y);
        let g = before.position() + Rotation2::new(before.theta) * d;
        let after = Pose::new(g.x, g.y, before.theta + tw.z);
        let n = Vector2::new(0.0, 1.0);
        PushObservation {
            contact_body: c,
            normal_body: n,
            pose_before: before,
            pose_after: after,
            pusher_before: before.to_world(Point2::from(c - n * 0.01)),
            pusher_after: after.to_world(Point2::from(c - n * 0.01)),
            com_body: Point2::origin(),
        }
    }

    #[test]
    fn exact_sticking_pushes_pull_h_to_the_truth() {
        let mut e = ParamEstimator::new(LimitSurface::with_h(0.04), 0.6, EstimatorConfig::default()).unwrap();
        for i in 0..10 {
            let c = Vector2::new(-0.04 + 0.01 * i as f64, -0.03);
            let r = e.observe(&observation(0.06, c, Vector2::new(0.0, 0.008)));
            assert!(matches!(r, Observed::Accepted { sliding: false, .. }), "{r:?}");
        }
        assert!((e.h() - 0.06).abs() < 0.002, "h = {}", e.h());
        assert_eq!(e.samples(), 10);
        assert_eq!(e.slides(), 0);
        assert!(e.h_trusted(0.05), "σ_h = {}", e.h_std());
    }

    #[test]
    fn bad_inputs_are_rejected_and_name_the_field() {
        let mut e = ParamEstimator::new(LimitSurface::with_h(0.04), 0.6, EstimatorConfig::default()).unwrap();
        let mut o = observation(0.06, Vector2::new(0.02, -0.03), Vector2::new(0.0, 0.008));
        o.pose_after.theta = f64::NAN;
        assert_eq!(
            e.observe(&o),
            Observed::Rejected(RejectReason::NonFinite {
                field: "pose_after.theta"
            })
        );
        o.pose_after.theta = 0.3;
        o.normal_body = Vector2::zeros();
        assert_eq!(e.observe(&o), Observed::Rejected(RejectReason::ZeroNormal));
        assert_eq!(e.rejected(), 2);
        assert_eq!(e.samples(), 0);
        assert_eq!(e.h(), 0.04);
        assert_eq!(e.mu_c(), 0.6);
    }

    #[test]
    fn config_errors_name_the_field() {
        let c = EstimatorConfig {
            h_bounds: [1.2, 3.0],
            ..EstimatorConfig::default()
        };
        assert!(c.validate().unwrap_err().to_string().starts_with("h_bounds:"));
        let c = EstimatorConfig {
            sigma_xy: -1.0,
            ..EstimatorConfig::default()
        };
        assert!(c.validate().unwrap_err().to_string().starts_with("sigma_xy:"));
        let e = ParamEstimator::new(LimitSurface::with_h(0.0), 0.6, EstimatorConfig::default());
        assert!(e.unwrap_err().to_string().starts_with("nominal.h:"));
        let e = ParamEstimator::new(LimitSurface::with_h(0.04), f64::NAN, EstimatorConfig::default());
        assert!(e.unwrap_err().to_string().starts_with("mu_c:"));
    }
}
