//! Motion-constraint regions (MCRs), the paper's Sec. 3.2 and Fig. 4, made
//! exact as DESIGN.md point 6 says.
//!
//! For a round that starts with the object's CoM at `p0` and a target CoM
//! `p*`, with `dist = ‖p* − p0‖`:
//! - `dist ≥ r_min`: an ellipse whose major axis runs from `p0` to `p*`
//!   (semi-major `dist/2`, centred at the midpoint) and whose minor axis is
//!   `k` times the major (Table 3: `k = 1/3`);
//! - `dist < r_min`: a circle of radius `r_min` around `p*` (Table 3:
//!   `r_min = 0.03 m`).
//!
//! Every MCR is `{p : ‖S (p − c)‖ ≤ 1}` for a 2×2 matrix `S` and centre `c`,
//! so that the MPC can impose it on predicted positions as a second-order
//! cone (softened with a slack there).
//!
//! ## Where we depart from the paper
//! With the major axis ending exactly at `p0`, the round's start lies on the
//! boundary and the slightest backward motion would end the round at once.
//! We grow both semi-axes of the ellipse by `margin` (default 5 mm, well
//! under the objects' size and the 15 mm success radius); `margin = 0`
//! gives the paper's region.

use crate::geometry::perp;
use nalgebra::{Matrix2, Point2, Vector2};
use serde::{Deserialize, Serialize};

/// MCR parameters (Table 3 defaults).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct McrParams {
    /// Ratio of minor to major axis of the ellipse (Table 3: 1/3).
    pub k: f64,
    /// Minimum MCR radius (Table 3: 0.03 m).
    pub r_min: f64,
    /// Growth of the ellipse's semi-axes (m); see the module docs.
    pub margin: f64,
}

impl Default for McrParams {
    fn default() -> Self {
        McrParams {
            k: 1.0 / 3.0,
            r_min: 0.03,
            margin: 0.005,
        }
    }
}

/// The shape of an MCR.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum McrShape {
    /// Centre, unit direction of the major axis, semi-axes `a ≥ b`.
    Ellipse {
        center: Point2<f64>,
        axis: Vector2<f64>,
        a: f64,
        b: f64,
    },
    Circle {
        center: Point2<f64>,
        radius: f64,
    },
}

/// A motion-constraint region in {W}.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mcr {
    pub shape: McrShape,
}

impl Mcr {
    /// The MCR of a round from `start` to `target` (CoM positions in {W}).
    pub fn for_round(start: Point2<f64>, target: Point2<f64>, params: &McrParams) -> Mcr {
        let d = target - start;
        let dist = d.norm();
        if dist < params.r_min || dist <= 0.0 {
            return Mcr {
                shape: McrShape::Circle {
                    center: target,
                    radius: params.r_min,
                },
            };
        }
        let a = dist / 2.0 + params.margin;
        let b = params.k * dist / 2.0 + params.margin;
        Mcr {
            shape: McrShape::Ellipse {
                center: start + d / 2.0,
                axis: d / dist,
                a,
                b,
            },
        }
    }

    pub fn center(&self) -> Point2<f64> {
        match self.shape {
            McrShape::Ellipse { center, .. } | McrShape::Circle { center, .. } => center,
        }
    }

    /// `S` with the MCR equal to `{p : ‖S (p − c)‖ ≤ 1}`.
    pub fn scale_matrix(&self) -> Matrix2<f64> {
        match self.shape {
            McrShape::Circle { radius, .. } => Matrix2::identity() / radius,
            McrShape::Ellipse { axis, a, b, .. } => {
                let minor = perp(axis);
                // Rows: the major and minor axis directions, scaled.
                Matrix2::new(axis.x / a, axis.y / a, minor.x / b, minor.y / b)
            }
        }
    }

    /// `‖S (p − c)‖`: below 1 inside, 1 on the boundary.
    pub fn level(&self, p: Point2<f64>) -> f64 {
        (self.scale_matrix() * (p - self.center())).norm()
    }

    pub fn contains(&self, p: Point2<f64>) -> bool {
        self.level(p) <= 1.0
    }

    /// Points on the boundary, for drawing.
    pub fn outline(&self, n: usize) -> Vec<Point2<f64>> {
        let s_inv = self.scale_matrix().try_inverse().unwrap_or_else(Matrix2::identity);
        let c = self.center();
        (0..n)
            .map(|i| {
                let t = i as f64 / n as f64 * std::f64::consts::TAU;
                c + s_inv * Vector2::new(t.cos(), t.sin())
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipse_spans_start_to_target() {
        let p = McrParams {
            margin: 0.0,
            ..McrParams::default()
        };
        let m = Mcr::for_round(Point2::new(0.1, 0.1), Point2::new(0.0, 0.0), &p);
        assert!(matches!(m.shape, McrShape::Ellipse { .. }));
        assert!((m.level(Point2::new(0.1, 0.1)) - 1.0).abs() < 1e-12);
        assert!((m.level(Point2::new(0.0, 0.0)) - 1.0).abs() < 1e-12);
        assert!(m.contains(Point2::new(0.05, 0.05)));
        // Minor semi-axis: k · dist / 2 across the axis.
        let dist = 0.1 * 2f64.sqrt();
        let minor = Vector2::new(-1.0, 1.0).normalize() * (dist / 6.0);
        assert!((m.level(Point2::new(0.05, 0.05) + minor) - 1.0).abs() < 1e-12);
        // With the default margin the start is strictly inside.
        let m = Mcr::for_round(Point2::new(0.1, 0.1), Point2::new(0.0, 0.0), &McrParams::default());
        assert!(m.level(Point2::new(0.1, 0.1)) < 0.95);
    }

    #[test]
    fn circle_when_close() {
        let m = Mcr::for_round(Point2::new(0.01, 0.0), Point2::new(0.0, 0.0), &McrParams::default());
        assert_eq!(
            m.shape,
            McrShape::Circle {
                center: Point2::new(0.0, 0.0),
                radius: 0.03
            }
        );
        assert!(m.contains(Point2::new(0.0, 0.029)) && !m.contains(Point2::new(0.0, 0.031)));
    }
}
