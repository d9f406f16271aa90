//! Which model to push with: the nominal one, the on-line estimate, or a
//! mix of the two.
//!
//! The estimator ([`crate::estimate`]) fits h and μ_c to the pushes it
//! sees under the quasi-static model of `docs/mechanics.md`. When the
//! object's physics is outside that model — a support pressure that is not
//! uniform, a centre of friction away from the CoM, a lagging pusher — the
//! fit can land far from anything useful: on a randomised cell an L's μ_c
//! came out 0.10–0.15 against a true 0.56–0.68, the motion cones it gave
//! the MPC were too narrow to steer, and greedy rounds from every point
//! stalled 2 cm from the goal until the decision limit.
//!
//! So an estimate has to earn its use. Every observed push is first
//! *predicted*, before the estimator sees it, by four candidate models —
//! (h, μ_c) from (nominal, nominal), (estimate, nominal), (nominal,
//! estimate) and (estimate, estimate) — each giving the object's
//! displacement for the pusher's measured displacement
//! ([`MotionCone::respond`], stick / slide / separate). Each candidate keeps
//! an exponentially forgotten sum of its squared prediction errors
//! (position, and angle times the executor's characteristic length), and the
//! episode pushes with the candidate whose sum is lowest. This is a
//! prequential test (each prediction is made before its outcome is used for
//! fitting), so an estimate that only explains the pushes it was fitted to
//! does not win by that; the forgetting (factor [`FORGET`] per push, a
//! memory of about 20 pushes) lets the choice follow a model that becomes
//! right later in the episode.

use crate::estimate::PushObservation;
use crate::geometry::wrap_angle;
use crate::limit_surface::LimitSurface;
use crate::motion_cone::MotionCone;
use nalgebra::Vector2;

/// The weight of the past in each candidate's error sum, per push.
pub const FORGET: f64 = 0.95;

/// The four candidates' running prediction errors.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ModelCheck {
    /// (h, μ_c) from: (nominal, nominal), (estimate, nominal), (nominal,
    /// estimate), (estimate, estimate).
    scores: [f64; 4],
    pushes: usize,
}

/// One candidate model: the limit-surface ratio h (m) and μ_c.
pub type Params = [f64; 2];

fn candidates(nominal: Params, estimate: Params) -> [Params; 4] {
    [nominal, [estimate[0], nominal[1]], [nominal[0], estimate[1]], estimate]
}

impl ModelCheck {
    /// Scores one push under each candidate built from `nominal` and
    /// `estimate` (the estimator's values *before* it sees this push);
    /// `length` (m) weighs the angle error against the position error.
    /// A push whose inputs are not finite changes nothing.
    pub fn observe(&mut self, obs: &PushObservation, nominal: Params, estimate: Params, length: f64) {
        let Some(n) = obs.normal_body.try_normalize(1e-12) else {
            return;
        };
        let b = obs.pose_before;
        let com_before = b.to_world(obs.com_body);
        let com_after = obs.pose_after.to_world(obs.com_body);
        let moved = b.vec_to_body(com_after - com_before);
        let turned = wrap_angle(obs.pose_after.theta - b.theta);
        let u = b.vec_to_body(obs.pusher_after - obs.pusher_before);
        if !(moved.x.is_finite() && moved.y.is_finite() && turned.is_finite() && u.x.is_finite() && u.y.is_finite()) {
            return;
        }
        let mut errors = [0.0; 4];
        for (e, [h, mu]) in errors.iter_mut().zip(candidates(nominal, estimate)) {
            if !(h.is_finite() && h > 0.0 && mu.is_finite() && mu >= 0.0) {
                return;
            }
            let twist = MotionCone::new(obs.contact_body, n, mu, LimitSurface::with_h(h))
                .respond(u)
                .twist;
            let dp = Vector2::new(twist.x, twist.y) - moved;
            let dt = (twist.z - turned) * length;
            *e = dp.norm_squared() + dt * dt;
        }
        for (s, e) in self.scores.iter_mut().zip(errors) {
            *s = *s * FORGET + e;
        }
        self.pushes += 1;
    }

    /// The candidate with the lowest error sum; with no push scored yet
    /// (or a tie), the more adapted one — `estimate` itself first.
    pub fn choose(&self, nominal: Params, estimate: Params) -> Params {
        let c = candidates(nominal, estimate);
        let mut best = 3;
        for i in [1, 2, 0] {
            if self.scores[i] < self.scores[best] {
                best = i;
            }
        }
        c[best]
    }

    /// Pushes scored so far.
    pub fn pushes(&self) -> usize {
        self.pushes
    }

    /// The candidates' error sums, in the order of [`ModelCheck::scores`]'
    /// documentation (m²).
    pub fn scores(&self) -> [f64; 4] {
        self.scores
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Pose;
    use nalgebra::Point2;

    /// A push of `u` (in {B}, the object at the origin) at a contact `c`
    /// with inward normal `n`, the object responding as (h, μ) say.
    fn push(c: Vector2<f64>, n: Vector2<f64>, u: Vector2<f64>, h: f64, mu: f64) -> PushObservation {
        let t = MotionCone::new(c, n, mu, LimitSurface::with_h(h)).respond(u).twist;
        let before = Pose::new(0.0, 0.0, 0.0);
        let after = Pose::new(t.x, t.y, t.z);
        // The object's origin is its CoM here; the pusher starts at the contact.
        let p0 = Point2::from(c);
        PushObservation {
            contact_body: c,
            normal_body: n,
            pose_before: before,
            pose_after: after,
            pusher_before: p0,
            pusher_after: p0 + u,
            com_body: Point2::origin(),
        }
    }

    #[test]
    fn a_wrong_friction_estimate_loses_to_the_nominal_one() {
        // The truth is the nominal μ 0.6; the estimate says 0.1. Off-centre
        // pushes at 20° from the normal stick under 0.6 and slide under 0.1.
        let (nominal, estimate) = ([0.04, 0.6], [0.04, 0.1]);
        let mut m = ModelCheck::default();
        assert_eq!(m.choose(nominal, estimate), estimate, "no evidence yet: the estimate");
        let c = Vector2::new(0.02, -0.05);
        let n = Vector2::new(0.0, 1.0);
        for k in 0..10 {
            let a: f64 = if k % 2 == 0 { 0.35 } else { -0.35 };
            let u = Vector2::new(a.sin(), a.cos()) * 0.003;
            m.observe(&push(c, n, u, 0.04, 0.6), nominal, estimate, 0.05);
        }
        assert_eq!(m.pushes(), 10);
        assert_eq!(m.choose(nominal, estimate), nominal, "{:?}", m.scores());
    }

    #[test]
    fn a_right_estimate_wins_and_each_parameter_is_judged_on_its_own() {
        // The truth: h 1.5× nominal, μ nominal; the estimate has h right
        // but μ wrong: the mix (estimated h, nominal μ) predicts best.
        let (nominal, estimate) = ([0.04, 0.6], [0.06, 0.1]);
        let mut m = ModelCheck::default();
        let c = Vector2::new(0.02, -0.05);
        let n = Vector2::new(0.0, 1.0);
        for k in 0..10 {
            let a: f64 = if k % 2 == 0 { 0.3 } else { -0.2 };
            let u = Vector2::new(a.sin(), a.cos()) * 0.003;
            m.observe(&push(c, n, u, 0.06, 0.6), nominal, estimate, 0.05);
        }
        assert_eq!(m.choose(nominal, estimate), [0.06, 0.6], "{:?}", m.scores());
        // A frictionless pusher: the estimate μ 0 beats the nominal 0.6.
        let (nominal, estimate) = ([0.04, 0.6], [0.04, 0.0]);
        let mut m = ModelCheck::default();
        for k in 0..10 {
            let a: f64 = if k % 2 == 0 { 0.3 } else { -0.3 };
            let u = Vector2::new(a.sin(), a.cos()) * 0.003;
            m.observe(&push(c, n, u, 0.04, 0.0), nominal, estimate, 0.05);
        }
        assert_eq!(m.choose(nominal, estimate), estimate, "{:?}", m.scores());
    }

    #[test]
    fn bad_inputs_change_nothing() {
        let mut m = ModelCheck::default();
        let c = Vector2::new(0.0, -0.05);
        let mut o = push(c, Vector2::new(0.0, 1.0), Vector2::new(0.0, 0.003), 0.04, 0.6);
        o.pose_after.x = f64::NAN;
        m.observe(&o, [0.04, 0.6], [0.04, 0.1], 0.05);
        let o = push(c, Vector2::zeros(), Vector2::new(0.0, 0.003), 0.04, 0.6);
        m.observe(&o, [0.04, 0.6], [0.04, 0.1], 0.05);
        let o = push(c, Vector2::new(0.0, 1.0), Vector2::new(0.0, 0.003), 0.04, 0.6);
        m.observe(&o, [0.04, 0.6], [f64::NAN, 0.1], 0.05);
        assert_eq!(m, ModelCheck::default());
    }
}
