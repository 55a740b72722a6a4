//! Top-view trajectory plots (ground truth vs estimate) with plotters, rendered into a buffer and
//! written as PNG with the `image` crate; text uses the embedded DejaVu Sans font, so no system
//! fonts are needed.

use std::path::Path;
use std::sync::Once;

use anyhow::{anyhow, Context, Result};
use nalgebra::Vector3;
use plotters::prelude::*;
use plotters::style::FontStyle;

const WIDTH: u32 = 900;
const HEIGHT: u32 = 800;
const FONT: &str = "sans-serif";

fn register_font() -> Result<()> {
    static ONCE: Once = Once::new();
    let mut result = Ok(());
    ONCE.call_once(|| {
        result = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
            .map_err(|_| anyhow!("the embedded DejaVu Sans font could not be loaded"));
    });
    result
}

/// The two axes of largest extent of the ground truth (the "top view": x-z for KITTI's
/// y-down camera frame, x-y for z-up worlds), in increasing axis order.
pub fn top_view_axes(points: &[Vector3<f64>]) -> (usize, usize) {
    let mut ext = [0.0f64; 3];
    for (axis, e) in ext.iter_mut().enumerate() {
        let (lo, hi) = points
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p[axis]), hi.max(p[axis]))
            });
        *e = if lo.is_finite() { hi - lo } else { 0.0 };
    }
    let drop = (0..3)
        .min_by(|&a, &b| ext[a].total_cmp(&ext[b]))
        .unwrap_or(1);
    match drop {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    }
}

/// Draws the ground truth and the (aligned) estimate from above into `path` (PNG).
pub fn plot_top_view(
    path: &Path,
    title: &str,
    gt: &[Vector3<f64>],
    est: &[Vector3<f64>],
) -> Result<()> {
    register_font()?;
    let (ax, ay) = top_view_axes(gt);
    let names = ["x", "y", "z"];
    let all = gt
        .iter()
        .chain(est)
        .filter(|p| p.iter().all(|v| v.is_finite()));
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for p in all {
        x0 = x0.min(p[ax]);
        x1 = x1.max(p[ax]);
        y0 = y0.min(p[ay]);
        y1 = y1.max(p[ay]);
    }
    if !x0.is_finite() {
        return Err(anyhow!("nothing to plot: no finite positions"));
    }
    // Equal scale on both axes, with a margin.
    let half = 0.5 * (x1 - x0).max(y1 - y0).max(1e-3) * 1.08;
    let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
    let (x_range, y_range) = ((cx - half)..(cx + half), (cy - half)..(cy + half));

    let mut buf = vec![255u8; (WIDTH * HEIGHT * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("plot: {e}"))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FONT, 22))
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(x_range, y_range)
            .map_err(|e| anyhow!("plot: {e}"))?;
        chart
            .configure_mesh()
            .x_desc(format!("{} [m]", names[ax]))
            .y_desc(format!("{} [m]", names[ay]))
            .label_style((FONT, 14))
            .draw()
            .map_err(|e| anyhow!("plot: {e}"))?;
        let line = |pts: &[Vector3<f64>]| -> Vec<(f64, f64)> {
            pts.iter().map(|p| (p[ax], p[ay])).collect()
        };
        chart
            .draw_series(LineSeries::new(line(gt), BLACK.stroke_width(2)))
            .map_err(|e| anyhow!("plot: {e}"))?
            .label("ground truth")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
        let blue = RGBColor(31, 119, 180);
        chart
            .draw_series(LineSeries::new(line(est), blue.stroke_width(2)))
            .map_err(|e| anyhow!("plot: {e}"))?
            .label("estimate (aligned)")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], blue.stroke_width(2))
            });
        if let Some(p) = gt.first() {
            chart
                .draw_series(std::iter::once(Circle::new(
                    (p[ax], p[ay]),
                    5,
                    GREEN.filled(),
                )))
                .map_err(|e| anyhow!("plot: {e}"))?
                .label("start")
                .legend(|(x, y)| Circle::new((x + 10, y), 5, GREEN.filled()));
        }
        chart
            .configure_series_labels()
            .label_font((FONT, 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| anyhow!("plot: {e}"))?;
        root.present().map_err(|e| anyhow!("plot: {e}"))?;
    }
    let img = image::RgbImage::from_raw(WIDTH, HEIGHT, buf)
        .ok_or_else(|| anyhow!("plot buffer has the wrong size"))?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    img.save(path)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
