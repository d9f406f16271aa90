//! # switchpush-viz
//!
//! SVG drawings of switchpush's objects and pushes, built with plotters'
//! SVG backend (no fonts or system libraries needed). The drawings are in
//! millimetres in the frame they name; they are documentation and debugging
//! aids, so nothing here feeds back into planning.

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use switchpush_core::Object;
use switchpush_core::sim::SimSample;
use thiserror::Error;

/// A drawing that could not be produced.
#[derive(Debug, Error)]
#[error("drawing: {0}")]
pub struct VizError(String);

fn err<E: std::fmt::Debug>(e: E) -> VizError {
    VizError(format!("{e:?}"))
}

const FILL: RGBColor = RGBColor(150, 180, 220);
const PUSH: RGBColor = RGBColor(200, 30, 30);
const COM: RGBColor = RGBColor(20, 120, 20);
const PUSHER: RGBColor = RGBColor(230, 120, 0);

fn mm(p: [f64; 2]) -> (f64, f64) {
    (p[0] * 1e3, p[1] * 1e3)
}

/// A square plotting range around the given points with a margin (mm).
fn square_range(points: &[(f64, f64)], margin: f64) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in points {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let half = 0.5 * (x1 - x0).max(y1 - y0) + margin;
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    ((cx - half, cx + half), (cy - half, cy + half))
}

fn footprint_mm(object: &Object) -> Vec<(f64, f64)> {
    object.polygon().to_xy().into_iter().map(mm).collect()
}

/// Draws an object in its frame {B}: footprint, frame origin, CoM, and the
/// numbered push points with their inward normals. For the paper's objects
/// Table 1's raw coordinates are drawn as hollow circles beside them.
pub fn object_svg(object: &Object) -> Result<String, VizError> {
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (640, 640)).into_drawing_area();
        draw_object(&root, object)?;
        root.present().map_err(err)?;
    }
    Ok(buf)
}

fn draw_object(root: &DrawingArea<SVGBackend<'_>, Shift>, object: &Object) -> Result<(), VizError> {
    let poly = footprint_mm(object);
    let mut extent = poly.clone();
    extent.push((0.0, 0.0));
    let ((x0, x1), (y0, y1)) = square_range(&extent, 25.0);
    let title = format!(
        "{}: area {:.0} mm², h = {:.1} mm",
        object.name(),
        object.polygon().area() * 1e6,
        object.limit_surface().h * 1e3
    );
    let mut chart = mm_chart(root, title, "{B}", (x0, x1), (y0, y1))?;

    chart
        .draw_series(std::iter::once(Polygon::new(poly.clone(), FILL.mix(0.6).filled())))
        .map_err(err)?;
    let mut outline = poly.clone();
    outline.push(poly[0]);
    chart
        .draw_series(std::iter::once(PathElement::new(outline, BLACK.stroke_width(2))))
        .map_err(err)?;

    // Frame {B}: x axis red-ish, y axis green-ish, 15 mm long.
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(0.0, 0.0), (15.0, 0.0)],
            BLACK.stroke_width(1),
        )))
        .map_err(err)?;
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(0.0, 0.0), (0.0, 15.0)],
            BLACK.stroke_width(1),
        )))
        .map_err(err)?;
    chart
        .draw_series(std::iter::once(
            EmptyElement::at((0.0, 0.0)) + Text::new("{B}", (-28, 4), ("sans-serif", 13).into_font()),
        ))
        .map_err(err)?;

    let com = mm([object.com().x, object.com().y]);
    chart
        .draw_series(std::iter::once(
            EmptyElement::at(com)
                + Cross::new((0, 0), 6, COM.stroke_width(2))
                + Text::new("CoM", (8, -4), ("sans-serif", 13).into_font().color(&COM)),
        ))
        .map_err(err)?;

    if let Some(t1) = object.table1() {
        chart
            .draw_series(t1.points.iter().map(|p| Circle::new(mm(*p), 6, BLACK.stroke_width(1))))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(Circle::new(mm(t1.com), 6, COM.stroke_width(1))))
            .map_err(err)?;
    }
    for pp in object.push_points() {
        let p = mm([pp.position.x, pp.position.y]);
        let tip = (p.0 + pp.normal.x * 10.0, p.1 + pp.normal.y * 10.0);
        chart
            .draw_series(std::iter::once(PathElement::new(vec![p, tip], PUSH.stroke_width(2))))
            .map_err(err)?;
        // Label outside the object, opposite the inward normal.
        let off = (-pp.normal.x * 18.0 - 8.0, pp.normal.y * 18.0 - 6.0);
        chart
            .draw_series(std::iter::once(
                EmptyElement::at(p)
                    + Circle::new((0, 0), 4, PUSH.filled())
                    + Text::new(
                        format!("#{}", pp.id),
                        (off.0 as i32, off.1 as i32),
                        ("sans-serif", 14).into_font().color(&PUSH),
                    ),
            ))
            .map_err(err)?;
    }
    Ok(())
}

/// A chart in millimetres of `frame` ({B} or {W}) over a range, titled.
fn mm_chart<'a, 'b>(
    root: &'a DrawingArea<SVGBackend<'b>, Shift>,
    title: String,
    frame: &str,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
) -> Result<ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>, VizError> {
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(format!("x in {frame} (mm)"))
        .y_desc(format!("y in {frame} (mm)"))
        .light_line_style(WHITE)
        .draw()
        .map_err(err)?;
    Ok(chart)
}

/// Draws a simulated push in {W}: object outlines along the way (at most
/// `outlines` of them), the pusher's path and its disk at the start and end.
pub fn push_svg(
    object: &Object,
    samples: &[SimSample],
    outlines: usize,
    pusher_radius: f64,
) -> Result<String, VizError> {
    if samples.is_empty() {
        return Err(VizError("no samples to draw".into()));
    }
    let world = |s: &SimSample| {
        let pose = switchpush_core::Pose::new(s.pose[0], s.pose[1], s.pose[2]);
        object
            .polygon()
            .transformed(&pose)
            .to_xy()
            .into_iter()
            .map(mm)
            .collect::<Vec<_>>()
    };
    let mut extent: Vec<(f64, f64)> = samples.iter().flat_map(world).collect();
    extent.extend(samples.iter().map(|s| mm(s.pusher)));
    let ((x0, x1), (y0, y1)) = square_range(&extent, 20.0);
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (720, 720)).into_drawing_area();
        let mut chart = mm_chart(
            &root,
            format!("{}: simulated push", object.name()),
            "{W}",
            (x0, x1),
            (y0, y1),
        )?;
        let k = outlines.max(2).min(samples.len());
        for i in 0..k {
            let idx = if k == 1 { 0 } else { i * (samples.len() - 1) / (k - 1) };
            let mut o = world(&samples[idx]);
            o.push(o[0]);
            let shade = 0.25 + 0.75 * (i as f64 / (k - 1).max(1) as f64);
            chart
                .draw_series(std::iter::once(PathElement::new(o, BLUE.mix(shade).stroke_width(1))))
                .map_err(err)?;
        }
        let path: Vec<_> = samples.iter().map(|s| mm(s.pusher)).collect();
        chart
            .draw_series(std::iter::once(PathElement::new(path.clone(), PUSHER.stroke_width(2))))
            .map_err(err)?;
        let r_px = {
            let (w, _) = root.dim_in_pixel();
            ((pusher_radius * 1e3) / (x1 - x0) * (w as f64 - 80.0)).max(2.0) as i32
        };
        for p in [path[0], path[path.len() - 1]] {
            chart
                .draw_series(std::iter::once(Circle::new(p, r_px, PUSHER.stroke_width(2))))
                .map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    Ok(buf)
}

/// Draws a switching-push episode in {W}: object outlines along the way,
/// the pusher's path (relocations dashed-light), the target, each round's
/// MCR and the push point it switched to.
pub fn episode_svg(object: &Object, episode: &switchpush_core::executor::Episode) -> Result<String, VizError> {
    use switchpush_core::Pose;
    let traj = &episode.trajectory;
    if traj.is_empty() {
        return Err(VizError("the episode has no trajectory".into()));
    }
    let outline = |pose: [f64; 3]| {
        object
            .polygon()
            .transformed(&Pose::new(pose[0], pose[1], pose[2]))
            .to_xy()
            .into_iter()
            .map(mm)
            .collect::<Vec<_>>()
    };
    let mut extent: Vec<(f64, f64)> = Vec::new();
    for t in traj {
        extent.extend(outline(t.pose));
        extent.push(mm(t.pusher));
    }
    extent.extend(outline(episode.goal));
    let ((x0, x1), (y0, y1)) = square_range(&extent, 20.0);
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (760, 760)).into_drawing_area();
        let title = format!(
            "{}: {} in {} decisions, {} switches",
            object.name(),
            if episode.success { "success" } else { "failure" },
            episode.decisions,
            episode.switches
        );
        let mut chart = mm_chart(&root, title, "{W}", (x0, x1), (y0, y1))?;
        // MCRs.
        for r in &episode.rounds {
            if let Some(m) = &r.mcr {
                let mut o: Vec<(f64, f64)> = m.outline(72).iter().map(|p| mm([p.x, p.y])).collect();
                o.push(o[0]);
                chart
                    .draw_series(std::iter::once(PathElement::new(o, COM.mix(0.35).stroke_width(1))))
                    .map_err(err)?;
            }
        }
        // Target.
        let mut goal = outline(episode.goal);
        goal.push(goal[0]);
        chart
            .draw_series(std::iter::once(Polygon::new(goal.clone(), COM.mix(0.12).filled())))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(PathElement::new(goal, COM.stroke_width(2))))
            .map_err(err)?;
        // Object outlines: the start, every round's start, and the end.
        let mut shown: Vec<usize> = vec![0, traj.len() - 1];
        for (i, w) in traj.windows(2).enumerate() {
            if w[0].round != w[1].round {
                shown.push(i + 1);
            }
        }
        shown.sort_unstable();
        shown.dedup();
        for (k, &i) in shown.iter().enumerate() {
            let mut o = outline(traj[i].pose);
            o.push(o[0]);
            let shade = 0.25 + 0.75 * (k as f64 / (shown.len() - 1).max(1) as f64);
            chart
                .draw_series(std::iter::once(PathElement::new(o, BLUE.mix(shade).stroke_width(1))))
                .map_err(err)?;
        }
        // Relocations, then pushing segments.
        for r in &episode.rounds {
            if r.relocation_path.len() > 1 {
                let p: Vec<_> = r.relocation_path.iter().map(|p| mm(*p)).collect();
                chart
                    .draw_series(std::iter::once(PathElement::new(p, PUSHER.mix(0.35).stroke_width(1))))
                    .map_err(err)?;
            }
        }
        for w in traj.windows(2) {
            if w[0].round == w[1].round {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![mm(w[0].pusher), mm(w[1].pusher)],
                        PUSHER.stroke_width(2),
                    )))
                    .map_err(err)?;
            }
        }
        // Switching points: where each round's push began, labelled by point id.
        for &i in &shown {
            let t = &traj[i];
            if let Some(r) = episode.rounds.get(t.round) {
                chart
                    .draw_series(std::iter::once(
                        EmptyElement::at(mm(t.pusher))
                            + Circle::new((0, 0), 3, PUSH.filled())
                            + Text::new(
                                format!("#{}", r.point),
                                (5, -12),
                                ("sans-serif", 12).into_font().color(&PUSH),
                            ),
                    ))
                    .map_err(err)?;
            }
        }
        root.present().map_err(err)?;
    }
    Ok(buf)
}

/// One curve of [`curves_svg`]: a mean line and, when given, the band
/// between a low and a high line (the spread over seeds).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Curve {
    pub name: String,
    /// `(x, mean, low, high)`.
    pub points: Vec<(f64, f64, f64, f64)>,
}

const CURVE_COLOURS: [RGBColor; 4] = [
    RGBColor(200, 30, 30),
    RGBColor(30, 90, 200),
    RGBColor(20, 140, 60),
    RGBColor(150, 60, 160),
];

/// A line chart of curves (training success against steps or time): each
/// curve's mean as a solid line and its low and high as thin lines, with a
/// legend. `y` is drawn over [0, 1].
pub fn curves_svg(title: &str, x_desc: &str, y_desc: &str, curves: &[Curve]) -> Result<String, VizError> {
    let x1 = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.0))
        .fold(0.0f64, f64::max)
        .max(1e-9);
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, (720, 440)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..x1, 0.0..1.0)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc(y_desc)
            .light_line_style(WHITE)
            .draw()
            .map_err(err)?;
        for (i, c) in curves.iter().enumerate() {
            let colour = CURVE_COLOURS[i % CURVE_COLOURS.len()];
            for pick in [
                |p: &(f64, f64, f64, f64)| (p.0, p.2),
                |p: &(f64, f64, f64, f64)| (p.0, p.3),
            ] {
                chart
                    .draw_series(LineSeries::new(
                        c.points.iter().map(pick),
                        colour.mix(0.35).stroke_width(1),
                    ))
                    .map_err(err)?;
            }
            chart
                .draw_series(LineSeries::new(
                    c.points.iter().map(|p| (p.0, p.1)),
                    colour.stroke_width(2),
                ))
                .map_err(err)?
                .label(c.name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::LowerRight)
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(buf)
}

#[cfg(test)]
mod curve_tests {
    use super::*;

    #[test]
    fn a_chart_of_curves_names_every_curve() {
        let c = |name: &str, k: f64| Curve {
            name: name.into(),
            points: (0..10).map(|i| (i as f64, k * i as f64 / 10.0, 0.0, 1.0)).collect(),
        };
        let svg = curves_svg("T", "epoch", "success", &[c("SP-MPC", 1.0), c("DDPG-HER", 0.5)]).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..40]);
        assert!(svg.contains("SP-MPC") && svg.contains("DDPG-HER") && svg.contains("epoch"));
        assert!(svg.matches("<polyline").count() >= 6, "three lines per curve");
    }
}
