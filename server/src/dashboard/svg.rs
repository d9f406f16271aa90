//! Inline SVG for the dashboard: a [`Scene`] maps the table's frame {W}
//! (metres, y up) onto the drawing (y down), and draws footprints at a
//! pose, paths, the pusher, push points with their normals and MCRs;
//! [`chart`] draws line charts (training curves). Every element carries a
//! class naming what it is (`footprint start`, `path object`, `mcr`,
//! `point chosen`), so the stylesheet colours them and tests can find them.

use crate::types::{Pose, Vec2};
use maud::{Markup, html};
use std::fmt::Write;

/// A square view of {W}: the drawing is `size` units wide, `(x0, y0)` to
/// `(x1, y1)` in metres is shown.
pub struct Scene {
    x0: f64,
    y1: f64,
    scale: f64,
    size: f64,
}

impl Scene {
    /// A square view holding every point with a margin of `margin` m.
    pub fn around(points: impl IntoIterator<Item = (f64, f64)>, margin: f64) -> Scene {
        let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for (x, y) in points {
            if x.is_finite() && y.is_finite() {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
        if !x0.is_finite() {
            (x0, x1, y0, y1) = (-0.1, 0.1, -0.1, 0.1);
        }
        let side = (x1 - x0).max(y1 - y0).max(1e-3) + 2.0 * margin;
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let size = 600.0;
        Scene {
            x0: cx - side / 2.0,
            y1: cy + side / 2.0,
            scale: size / side,
            size,
        }
    }

    /// The drawing's coordinates of a point of {W}.
    pub fn at(&self, x: f64, y: f64) -> (f64, f64) {
        ((x - self.x0) * self.scale, (self.y1 - y) * self.scale)
    }

    /// A length of {W} in the drawing's units.
    pub fn len(&self, d: f64) -> f64 {
        d * self.scale
    }

    fn points(&self, pts: impl IntoIterator<Item = (f64, f64)>) -> String {
        let mut s = String::new();
        for (x, y) in pts {
            let (u, v) = self.at(x, y);
            let _ = write!(s, "{u:.1},{v:.1} ");
        }
        s.trim_end().to_string()
    }

    /// The `<svg>` element around `body`, with a title for screen readers.
    pub fn svg(&self, id: &str, title: &str, body: Markup) -> Markup {
        html! {
            svg id=(id) class="scene" viewBox={"0 0 " (self.size) " " (self.size)} role="img"
                xmlns="http://www.w3.org/2000/svg" {
                title { (title) }
                (body)
            }
        }
    }

    /// A polygon of {B} placed at `pose`.
    pub fn footprint(&self, polygon: &[Vec2], pose: &Pose, class: &str) -> Markup {
        let (s, c) = pose.theta.sin_cos();
        let pts = self.points(
            polygon
                .iter()
                .map(|p| (pose.x + c * p.x - s * p.y, pose.y + s * p.x + c * p.y)),
        );
        html! { polygon class={"footprint " (class)} points=(pts) {} }
    }

    /// A polyline through points of {W}.
    pub fn path(&self, pts: impl IntoIterator<Item = (f64, f64)>, class: &str) -> Markup {
        html! { polyline class={"path " (class)} points=(self.points(pts)) {} }
    }

    /// A disk at a point of {W} of radius `r` m.
    pub fn disk(&self, x: f64, y: f64, r: f64, class: &str) -> Markup {
        let (u, v) = self.at(x, y);
        html! { circle class=(class) cx=(fmt1(u)) cy=(fmt1(v)) r=(fmt1(self.len(r).max(1.5))) {} }
    }

    /// A marker at a pose: a disk with a tick along θ.
    pub fn pose_marker(&self, pose: &Pose, class: &str) -> Markup {
        let (u, v) = self.at(pose.x, pose.y);
        let l = 18.0;
        let (du, dv) = (l * pose.theta.cos(), -l * pose.theta.sin());
        html! {
            g class={"pose " (class)} {
                circle cx=(fmt1(u)) cy=(fmt1(v)) r="4" {}
                line x1=(fmt1(u)) y1=(fmt1(v)) x2=(fmt1(u + du)) y2=(fmt1(v + dv)) {}
            }
        }
    }

    /// A segment of {W}.
    pub fn segment(&self, a: (f64, f64), b: (f64, f64), class: &str) -> Markup {
        let (u0, v0) = self.at(a.0, a.1);
        let (u1, v1) = self.at(b.0, b.1);
        html! { line class=(class) x1=(fmt1(u0)) y1=(fmt1(v0)) x2=(fmt1(u1)) y2=(fmt1(v1)) {} }
    }

    /// An ellipse of {W}: centre, unit major axis, semi-axes (m).
    pub fn ellipse(&self, c: (f64, f64), axis: (f64, f64), a: f64, b: f64, class: &str) -> Markup {
        let (u, v) = self.at(c.0, c.1);
        // The drawing's y points down: the angle changes sign.
        let deg = -axis.1.atan2(axis.0).to_degrees();
        html! {
            ellipse class=(class) cx=(fmt1(u)) cy=(fmt1(v)) rx=(fmt1(self.len(a))) ry=(fmt1(self.len(b)))
                transform={"rotate(" (fmt1(deg)) " " (fmt1(u)) " " (fmt1(v)) ")"} {}
        }
    }

    /// A text label at a point of {W}.
    pub fn label(&self, x: f64, y: f64, text: &str, class: &str) -> Markup {
        let (u, v) = self.at(x, y);
        html! { text class=(class) x=(fmt1(u + 5.0)) y=(fmt1(v - 5.0)) { (text) } }
    }
}

fn fmt1(v: f64) -> String {
    format!("{v:.1}")
}

/// One line of a [`chart`]: its name (the legend), a class for its colour,
/// its points, and the y range it is drawn on (`None`: its own extent).
pub struct Series<'a> {
    pub name: &'a str,
    pub class: &'a str,
    pub points: Vec<(f64, f64)>,
    pub y_range: Option<(f64, f64)>,
}

/// A line chart of several series sharing the x axis (each on its own y
/// range, drawn as a fraction of the height; the legend gives the range).
/// Each series is a `polyline` with `data-series` its name and
/// `data-count` its number of points, and a `circle` per point.
pub fn chart(id: &str, x_label: &str, series: &[Series<'_>]) -> Markup {
    let (w, h, left, bottom, top) = (600.0, 260.0, 40.0, 30.0, 10.0);
    let plot_h = h - bottom - top;
    let xmax = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .filter(|x| x.is_finite())
        .fold(1.0f64, f64::max);
    let xmin = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .filter(|x| x.is_finite())
        .fold(xmax, f64::min)
        .min(0.0);
    let span = (xmax - xmin).max(1e-9);
    let sx = |x: f64| left + (x - xmin) / span * (w - left - 10.0);
    html! {
        figure.chart {
            svg id=(id) viewBox={"0 0 " (w) " " (h)} role="img" xmlns="http://www.w3.org/2000/svg" {
                title { "chart against " (x_label) }
                line.axis x1=(left) y1=(h - bottom) x2=(w - 10.0) y2=(h - bottom) {}
                line.axis x1=(left) y1=(top) x2=(left) y2=(h - bottom) {}
                text.tick x=(left) y=(h - 10.0) { (fmt_tick(xmin)) }
                text.tick x=(w - 40.0) y=(h - 10.0) { (fmt_tick(xmax)) }
                text.tick x=((w) / 2.0) y=(h - 10.0) { (x_label) }
                @for s in series {
                    @let (lo, hi) = s.y_range.unwrap_or_else(|| extent(&s.points));
                    @let sy = |y: f64| top + plot_h * (1.0 - ((y - lo) / (hi - lo).max(1e-12)).clamp(0.0, 1.0));
                    @let pts: Vec<(f64, f64)> = s.points.iter().filter(|p| p.0.is_finite() && p.1.is_finite()).map(|&(x, y)| (sx(x), sy(y))).collect();
                    polyline class={"series " (s.class)} data-series=(s.name) data-count=(pts.len())
                        points=(pts.iter().map(|(u, v)| format!("{u:.1},{v:.1}")).collect::<Vec<_>>().join(" ")) {}
                    @for (u, v) in &pts {
                        circle class={"dot " (s.class)} cx=(fmt1(*u)) cy=(fmt1(*v)) r="2" {}
                    }
                }
            }
            figcaption {
                @for s in series {
                    @let (lo, hi) = s.y_range.unwrap_or_else(|| extent(&s.points));
                    span class={"legend " (s.class)} { (s.name) " (" (fmt_tick(lo)) "–" (fmt_tick(hi)) ")" }
                }
            }
        }
    }
}

fn extent(points: &[(f64, f64)]) -> (f64, f64) {
    let (lo, hi) = points
        .iter()
        .map(|p| p.1)
        .filter(|y| y.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| (a.min(y), b.max(y)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        (lo - 0.5, hi + 0.5)
    } else {
        (lo, hi)
    }
}

fn fmt_tick(v: f64) -> String {
    if v == 0.0 || (v.abs() >= 0.01 && v.abs() < 10_000.0) {
        let s = format!("{v:.2}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{v:.1e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scene_flips_y_and_keeps_the_points_inside() {
        let s = Scene::around([(-0.1, -0.1), (0.1, 0.1)], 0.0);
        let (u0, v0) = s.at(-0.1, -0.1);
        let (u1, v1) = s.at(0.1, 0.1);
        assert!((u0 - 0.0).abs() < 1e-9 && (v0 - 600.0).abs() < 1e-9, "{u0} {v0}");
        assert!((u1 - 600.0).abs() < 1e-9 && (v1 - 0.0).abs() < 1e-9, "{u1} {v1}");
    }

    #[test]
    fn a_footprint_is_placed_at_its_pose() {
        let s = Scene::around([(0.0, 0.0), (1.0, 1.0)], 0.0);
        let square = [Vec2 { x: 0.0, y: 0.0 }, Vec2 { x: 0.1, y: 0.0 }];
        let pose = Pose {
            x: 0.5,
            y: 0.5,
            theta: std::f64::consts::FRAC_PI_2,
        };
        let m = s.footprint(&square, &pose, "start").into_string();
        // (0.1, 0) turned by 90° lands at (0.5, 0.6): (300, 240) drawn.
        assert!(m.contains("300.0,300.0 300.0,240.0"), "{m}");
    }

    #[test]
    fn a_chart_has_one_polyline_per_series_with_its_count() {
        let m = chart(
            "c",
            "epoch",
            &[Series {
                name: "success",
                class: "success",
                points: vec![(1.0, 0.1), (2.0, 0.5), (3.0, f64::NAN)],
                y_range: Some((0.0, 1.0)),
            }],
        )
        .into_string();
        assert!(m.contains(r#"data-series="success" data-count="2""#), "{m}");
        assert_eq!(m.matches("<circle").count(), 2);
    }
}
