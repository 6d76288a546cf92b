//! Pictures (PNG): the training curve of a run, and attitude against time of maneuvers.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use crate::trainer::UpdateRecord;
use crate::TrainError;

fn fonts() {
    static ONCE: Once = Once::new();
    // the font is compiled in (dejavu), so pictures need nothing installed
    ONCE.call_once(|| {
        let _ = register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    });
}

fn err(e: impl std::fmt::Display) -> TrainError {
    TrainError::Io(format!("plot: {e}"))
}

/// One panel of the training curve: a series against millions of steps.
fn panel(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    caption: &str,
    x_max: f64,
    y: std::ops::Range<f64>,
    points: impl Iterator<Item = (f64, f64)>,
    color: &RGBColor,
) -> Result<(), TrainError> {
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..x_max, y)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("steps (millions)")
        .draw()
        .map_err(err)?;
    chart
        .draw_series(LineSeries::new(points, color))
        .map_err(err)?;
    Ok(())
}

/// Mean return and success rate against training steps.
pub fn training_curve(
    records: &[UpdateRecord],
    title: &str,
    path: &Path,
) -> Result<(), TrainError> {
    fonts();
    let root = BitMapBackend::new(path, (1000, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let (upper, lower) = root.split_vertically(280);
    let x_max = (records.iter().map(|r| r.steps).max().unwrap_or(1) as f64 / 1e6).max(1e-6);
    let (lo, hi) = records.iter().fold((f64::MAX, f64::MIN), |(a, b), r| {
        (a.min(r.mean_return), b.max(r.mean_return))
    });
    let (lo, hi) = if lo < hi { (lo, hi) } else { (0.0, 1.0) };
    let steps = |r: &UpdateRecord| r.steps as f64 / 1e6;
    panel(
        &upper,
        &format!("{title}: mean episode return"),
        x_max,
        lo..hi + (hi - lo) * 0.05,
        records.iter().map(|r| (steps(r), r.mean_return)),
        &BLUE,
    )?;
    panel(
        &lower,
        "success rate (every axis within tolerance at the end)",
        x_max,
        0.0..1.0,
        records.iter().map(|r| (steps(r), r.success_rate)),
        &RED,
    )?;
    root.present().map_err(err)
}

/// One episode of an attitude plot: a label and, per axis (roll, pitch, yaw),
/// `(t s, error deg)` points.
pub type Curve = (String, [Vec<(f64, f64)>; 3]);

/// Attitude error against time for several episodes, one panel per axis (roll, pitch,
/// yaw, the error being the rotation vector's component toward the target), with the
/// success tolerance as a band around zero.
pub fn attitude_plot(
    curves: &[Curve],
    title: &str,
    tolerance: f64,
    path: &Path,
) -> Result<(), TrainError> {
    fonts();
    let root = BitMapBackend::new(path, (1000, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(title, ("sans-serif", 24)).map_err(err)?;
    let panels = root.split_evenly((3, 1));
    let t_max = curves
        .iter()
        .flat_map(|c| c.1.iter().flat_map(|a| a.iter().map(|p| p.0)))
        .fold(1e-6, f64::max);
    for (axis, (area, name)) in panels.iter().zip(["roll", "pitch", "yaw"]).enumerate() {
        let (lo, hi) = curves
            .iter()
            .flat_map(|c| c.1[axis].iter().map(|p| p.1))
            .fold((-tolerance, tolerance), |(a, b), y| (a.min(y), b.max(y)));
        let pad = (hi - lo) * 0.05 + 1.0;
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..t_max, lo - pad..hi + pad)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .y_desc(format!("{name} error (deg)"))
            .draw()
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(0.0, -tolerance), (t_max, tolerance)],
                RGBColor(200, 230, 200).filled(),
            )))
            .map_err(err)?;
        for (i, (label, axes)) in curves.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    axes[axis].iter().copied(),
                    color.stroke_width(2),
                ))
                .map_err(err)?
                .label(label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2))
                });
        }
        if axis == 0 && curves.len() <= 16 {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(err)?;
        }
    }
    root.present().map_err(err)
}

/// One family of a robustness sweep: its name, the unit of its levels, and per policy a
/// label and `(level, success rate)` points.
pub type SweepFamily = (String, String, Vec<(String, Vec<(f64, f64)>)>);

/// Success rate against perturbation level, one panel per family, one line per policy.
pub fn robustness_plot(
    families: &[SweepFamily],
    title: &str,
    path: &Path,
) -> Result<(), TrainError> {
    fonts();
    let cols = 3;
    let rows = families.len().div_ceil(cols).max(1);
    let root = BitMapBackend::new(path, (1200, 300 * rows as u32 + 40)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(title, ("sans-serif", 24)).map_err(err)?;
    let panels = root.split_evenly((rows, cols));
    for (area, (name, unit, lines)) in panels.iter().zip(families) {
        let x_max = lines
            .iter()
            .flat_map(|l| l.1.iter().map(|p| p.0))
            .fold(1e-6, f64::max);
        let mut chart = ChartBuilder::on(area)
            .caption(name.as_str(), ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(45)
            .build_cartesian_2d(0.0..x_max * 1.05, 0.0..1.05)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(unit.as_str())
            .y_desc("success")
            .draw()
            .map_err(err)?;
        for (i, (label, points)) in lines.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    points.iter().copied(),
                    color.stroke_width(2),
                ))
                .map_err(err)?
                .label(label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], color.stroke_width(2))
                });
            chart
                .draw_series(points.iter().map(|p| Circle::new(*p, 3, color.filled())))
                .map_err(err)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)
}
