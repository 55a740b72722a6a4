//! The loss curves of a run as a PNG (plotters into a buffer, written with `image`; text in the
//! embedded DejaVu Sans, so no system fonts are needed).

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::train::LogRow;

const FONT: &str = "sans-serif";
const WIDTH: u32 = 900;
const HEIGHT: u32 = 560;

fn register_font() -> Result<(), String> {
    static ONCE: Once = Once::new();
    let mut result = Ok(());
    ONCE.call_once(|| {
        result = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
            .map_err(|_| "the embedded DejaVu Sans font could not be loaded".to_string());
    });
    result
}

/// Plots `total`, `lp`, `lwp` and `ld` of `rows` against the step into `path`.
///
/// # Errors
/// Nothing to plot, or a failing write.
pub fn plot_losses(path: &Path, title: &str, rows: &[LogRow]) -> Result<(), String> {
    if rows.is_empty() {
        return Err("no log rows yet".into());
    }
    register_font()?;
    type Series = (&'static str, RGBColor, fn(&LogRow) -> f32);
    let series: [Series; 4] = [
        ("total", BLACK, |r| r.terms.total),
        ("L_p", RGBColor(31, 119, 180), |r| r.terms.lp),
        ("L_wp", RGBColor(255, 127, 14), |r| r.terms.lwp),
        ("L_d", RGBColor(44, 160, 44), |r| r.terms.ld),
    ];
    let x1 = rows.iter().map(|r| r.step).max().unwrap_or(1).max(1) as f64;
    let y1 = rows
        .iter()
        .flat_map(|r| series.iter().map(move |s| (s.2)(r)))
        .filter(|v| v.is_finite())
        .fold(0.0f32, f32::max)
        .max(1e-3) as f64
        * 1.05;
    let e = |e: DrawingAreaErrorKind<_>| format!("plot: {e}");
    let mut buf = vec![255u8; (WIDTH * HEIGHT * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("{title}: training losses"), (FONT, 22))
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..x1, 0.0..y1)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("step")
            .y_desc("loss")
            .label_style((FONT, 14))
            .draw()
            .map_err(e)?;
        for (name, colour, f) in series {
            if rows.iter().all(|r| f(r) == 0.0) {
                continue;
            }
            let pts: Vec<(f64, f64)> = rows.iter().map(|r| (r.step as f64, f(r) as f64)).collect();
            chart
                .draw_series(LineSeries::new(pts, colour.stroke_width(2)))
                .map_err(e)?
                .label(name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .label_font((FONT, 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(e)?;
        root.present().map_err(e)?;
    }
    let img = image::RgbImage::from_raw(WIDTH, HEIGHT, buf)
        .ok_or_else(|| "plot buffer has the wrong size".to_string())?;
    let tmp = path.with_extension("png.tmp");
    img.save_with_format(&tmp, image::ImageFormat::Png)
        .map_err(|e| format!("{}: {e}", tmp.display()))?;
    std::fs::rename(&tmp, path).map_err(|e| format!("{}: {e}", path.display()))
}
