//! The motion cone of a point contact (Mason 1986; Lynch & Mason 1996):
//! the set of pusher velocities that keep the contact sticking.
//!
//! The friction cone at the contact is spanned by `f± = n ± μ_c t`, with `n`
//! the unit inward normal and `t = perp(n)`. Mapping each edge through the
//! limit surface gives the contact-point velocity it produces,
//! `v± = M(c) f±` ([`LimitSurface::force_to_contact_velocity`]); a pusher
//! velocity sticks exactly when it lies in the cone spanned by `v+` and `v−`.
//! Outside it the contact slides, and the object moves as if pushed by the
//! friction-cone edge on the side of the pusher's motion, with only the
//! normal component of the pusher velocity transmitted. A pusher velocity
//! with no component into the object separates.
//!
//! This is DESIGN.md point 4: under the limit-surface model this is the
//! sticking condition. The paper's eq. 9 instead constrains the pusher
//! velocity by the friction cone itself; [`MotionCone::in_friction_cone`]
//! keeps that test for the ablation.

use crate::geometry::perp;
use crate::limit_surface::LimitSurface;
use nalgebra::{Matrix2, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Contact mode of a single-point push over one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ContactMode {
    /// The contact point moves with the pusher.
    Stick,
    /// The pusher slides along the object's boundary while pushing it.
    Slide,
    /// The pusher is not pushing (moving away, or not in contact).
    Separate,
}

impl ContactMode {
    pub fn as_str(&self) -> &'static str {
        match self {
            ContactMode::Stick => "stick",
            ContactMode::Slide => "slide",
            ContactMode::Separate => "separate",
        }
    }
}

/// The object's response to a pusher displacement at a contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactResponse {
    pub mode: ContactMode,
    /// Body twist of the object at its CoM, in {B}: `(Δx, Δy, Δω)` for the
    /// given pusher displacement.
    pub twist: Vector3<f64>,
    /// Displacement of the pusher relative to the object's contact point
    /// (tangential when sliding, zero when sticking).
    pub slip: Vector2<f64>,
}

/// The motion cone of one contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionCone {
    /// Contact point relative to the CoM, in {B}.
    pub c: Vector2<f64>,
    /// Unit inward normal at the contact, in {B}.
    pub n: Vector2<f64>,
    /// Pusher–object friction coefficient μ_c (Table 3: 0.6).
    pub mu: f64,
    ls: LimitSurface,
    m: Matrix2<f64>,
    m_inv: Matrix2<f64>,
}

impl MotionCone {
    /// The motion cone at contact point `c` (relative to the CoM) with unit
    /// inward normal `n`, friction `mu ≥ 0`, for limit surface `ls`.
    pub fn new(c: Vector2<f64>, n: Vector2<f64>, mu: f64, ls: LimitSurface) -> Self {
        let n = n.normalize();
        let m = ls.force_to_contact_velocity(c);
        // M is symmetric positive definite (identity plus a rank-one PSD term).
        let m_inv = m.try_inverse().unwrap_or_else(Matrix2::identity);
        MotionCone {
            c,
            n,
            mu: mu.max(0.0),
            ls,
            m,
            m_inv,
        }
    }

    /// Unit tangent, `perp(n)`.
    pub fn t(&self) -> Vector2<f64> {
        perp(self.n)
    }

    /// The friction-cone edges `(n + μt, n − μt)`.
    pub fn friction_edges(&self) -> (Vector2<f64>, Vector2<f64>) {
        let t = self.t();
        (self.n + t * self.mu, self.n - t * self.mu)
    }

    /// The motion-cone edges `(v+, v−)`: contact velocities produced by the
    /// friction-cone edges, normalised.
    pub fn edges(&self) -> (Vector2<f64>, Vector2<f64>) {
        let (fp, fm) = self.friction_edges();
        ((self.m * fp).normalize(), (self.m * fm).normalize())
    }

    /// Whether pusher velocity `u` (in {B}) keeps the contact sticking.
    /// `tol` is a relative tolerance on the friction-cone test.
    pub fn contains(&self, u: Vector2<f64>, tol: f64) -> bool {
        let f = self.m_inv * u;
        let fn_ = f.dot(&self.n);
        fn_ > 0.0 && f.dot(&self.t()).abs() <= self.mu * fn_ + tol * f.norm()
    }

    /// The paper's eq. 9: `u` within the friction cone itself (the pusher
    /// velocity, not the force, constrained by `μ_c`).
    pub fn in_friction_cone(&self, u: Vector2<f64>) -> bool {
        let t = self.t();
        (-self.n * self.mu + t).dot(&u) <= 0.0 && (-self.n * self.mu - t).dot(&u) <= 0.0
    }

    /// The object's response to a pusher displacement `u` (in {B}) at this
    /// contact, under quasi-static stick / slide / separation.
    pub fn respond(&self, u: Vector2<f64>) -> ContactResponse {
        let un = u.dot(&self.n);
        if un <= 0.0 {
            return ContactResponse {
                mode: ContactMode::Separate,
                twist: Vector3::zeros(),
                slip: u,
            };
        }
        if self.contains(u, 1e-12) {
            return ContactResponse {
                mode: ContactMode::Stick,
                twist: self.ls.b_matrix(self.c) * u,
                slip: Vector2::zeros(),
            };
        }
        // Sliding: the force sits on the friction-cone edge on the side of
        // the pusher's motion relative to the object.
        let f = self.m_inv * u;
        let t = self.t();
        let side = if f.dot(&t) >= 0.0 { 1.0 } else { -1.0 };
        let f_edge = self.n + t * (side * self.mu);
        let v_edge = self.m * f_edge;
        let vn = v_edge.dot(&self.n);
        if vn <= 1e-12 {
            // The edge velocity has no normal component, so no sliding
            // motion can keep contact; the pusher carries the object along.
            return ContactResponse {
                mode: ContactMode::Stick,
                twist: self.ls.b_matrix(self.c) * u,
                slip: Vector2::zeros(),
            };
        }
        // Scale so that the contact point's normal velocity equals the pusher's.
        let k = un / vn;
        let twist = self.ls.twist_from_force(self.c, f_edge) * k;
        ContactResponse {
            mode: ContactMode::Slide,
            twist,
            slip: u - v_edge * k,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::limit_surface::point_velocity;

    fn cone(mu: f64) -> MotionCone {
        MotionCone::new(
            Vector2::new(0.03, -0.05),
            Vector2::new(0.0, 1.0),
            mu,
            LimitSurface::with_h(0.04),
        )
    }

    #[test]
    fn edges_bound_the_sticking_set() {
        let mc = cone(0.6);
        let (vp, vm) = mc.edges();
        // Directions just inside each edge stick, just outside slide.
        let rot = |v: Vector2<f64>, a: f64| Vector2::new(v.x * a.cos() - v.y * a.sin(), v.x * a.sin() + v.y * a.cos());
        // vp is counter-clockwise of vm (it comes from n + μt, t = perp(n)).
        assert!(crate::geometry::cross(vm, vp) > 0.0);
        assert!(mc.contains(rot(vp, -1e-3), 1e-12));
        assert!(!mc.contains(rot(vp, 1e-3), 1e-12));
        assert!(mc.contains(rot(vm, 1e-3), 1e-12));
        assert!(!mc.contains(rot(vm, -1e-3), 1e-12));
    }

    #[test]
    fn slide_keeps_contact_and_slips_tangentially() {
        let mc = cone(0.3);
        let u = Vector2::new(0.8, 0.5) * 1e-3; // far outside the cone
        let r = mc.respond(u);
        assert_eq!(r.mode, ContactMode::Slide);
        let vc = point_velocity(&r.twist, mc.c);
        // Normal components match, slip is tangential, and in the direction
        // of the pusher's tangential motion.
        assert!((vc.dot(&mc.n) - u.dot(&mc.n)).abs() < 1e-15);
        assert!(r.slip.dot(&mc.n).abs() < 1e-15);
        assert!((vc + r.slip - u).norm() < 1e-15);
        // The pusher moves in +x relative to the object: it slips in +x.
        assert!(r.slip.x > 0.0);
    }

    #[test]
    fn frictionless_pusher_always_slides() {
        let mc = cone(0.0);
        for a in [-0.5f64, -0.1, 0.0, 0.1, 0.5] {
            let u = Vector2::new(a.sin(), a.cos()) * 1e-3;
            assert_eq!(mc.respond(u).mode, ContactMode::Slide, "angle {a}");
        }
        // The transmitted force is the normal itself: the twist is along the
        // limit-surface normal of (n, c × n).
        let r = mc.respond(Vector2::new(0.0, 1e-3));
        let expect = LimitSurface::with_h(0.04).twist_from_force(mc.c, mc.n);
        assert!((r.twist.normalize() - expect.normalize()).norm() < 1e-12);
    }

    #[test]
    fn moving_away_separates() {
        let r = cone(0.6).respond(Vector2::new(0.001, -0.0001));
        assert_eq!(r.mode, ContactMode::Separate);
        assert_eq!(r.twist, Vector3::zeros());
    }

    #[test]
    fn friction_cone_of_eq9_differs_from_motion_cone() {
        // Off-centre contact: the paper's constraint admits velocities that
        // the motion cone says slide.
        let mc = cone(0.6);
        let t = mc.t();
        let mut disagree = 0;
        for i in 0..200 {
            let a = -1.0 + 2.0 * i as f64 / 199.0;
            let u = mc.n + t * a;
            if mc.in_friction_cone(u) != mc.contains(u, 1e-12) {
                disagree += 1;
            }
        }
        assert!(disagree > 10, "only {disagree} of 200 directions disagree");
    }
}
