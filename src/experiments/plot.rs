//! PNG figures for the experiment reports (plotters, bitmap backend, the bundled DejaVu Sans font so
//! nothing depends on the system's fonts).

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;

use crate::error::{Error, Result};

/// DejaVu Sans (assets/fonts, with its licence).
static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
static REGISTERED: OnceLock<bool> = OnceLock::new();

fn font() -> Result<()> {
    let ok = REGISTERED.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok()
    });
    if *ok {
        Ok(())
    } else {
        Err(Error::invalid(
            "plot",
            "the bundled font could not be loaded",
        ))
    }
}

fn plot_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::invalid(
        path.display().to_string(),
        format!("drawing the figure: {e}"),
    )
}

/// Palette for series.
const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// One panel of points per series against the experiment index: Figure 11's layout. `panels` are
/// (title, y label, series), each series (name, points).
pub type Series = (String, Vec<(f64, f64)>);

/// Stacked scatter-and-line panels sharing an x axis, written as a PNG.
pub fn panels(path: &Path, x_label: &str, panels: &[(String, String, Vec<Series>)]) -> Result<()> {
    font()?;
    let size = (900, 300 * panels.len() as u32);
    let mut buf = rgb_buffer(size)?;
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_error(path, e))?;
        let areas = root.split_evenly((panels.len(), 1));
        for (area, (title, y_label, series)) in areas.iter().zip(panels) {
            let pts: Vec<(f64, f64)> = series.iter().flat_map(|s| s.1.iter().copied()).collect();
            let (x0, x1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| {
                (a.0.min(p.0), a.1.max(p.0))
            });
            let (y0, y1) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |a, p| {
                (a.0.min(p.1), a.1.max(p.1))
            });
            let pad = ((y1 - y0) * 0.1).max(1e-6);
            let (x0, x1) = if x0.is_finite() {
                (x0 - 0.5, x1 + 0.5)
            } else {
                (0.0, 1.0)
            };
            let (y0, y1) = if y0.is_finite() {
                (y0 - pad, y1 + pad)
            } else {
                (0.0, 1.0)
            };
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 20))
                .margin(8)
                .x_label_area_size(35)
                .y_label_area_size(75)
                .build_cartesian_2d(x0..x1, y0..y1)
                .map_err(|e| plot_error(path, e))?;
            chart
                .configure_mesh()
                .x_desc(x_label)
                .y_desc(y_label.as_str())
                .y_label_formatter(&|v| format!("{v:.4}"))
                .draw()
                .map_err(|e| plot_error(path, e))?;
            for (i, (name, points)) in series.iter().enumerate() {
                let c = COLOURS[i % COLOURS.len()];
                chart
                    .draw_series(LineSeries::new(points.iter().copied(), c.stroke_width(1)))
                    .map_err(|e| plot_error(path, e))?
                    .label(name.as_str())
                    .legend(move |(x, y)| Circle::new((x + 10, y), 4, c.filled()));
                chart
                    .draw_series(points.iter().map(|p| Circle::new(*p, 3, c.filled())))
                    .map_err(|e| plot_error(path, e))?;
            }
            if series.len() > 1 {
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.8))
                    .border_style(BLACK)
                    .draw()
                    .map_err(|e| plot_error(path, e))?;
            }
        }
        root.present().map_err(|e| plot_error(path, e))?;
    }
    write_png(path, size, buf)
}

/// One bar chart: (title, y label, [(category, value)]).
pub type BarChart = (String, String, Vec<(String, f64)>);

/// Side-by-side bar charts, one per metric.
pub fn bars(path: &Path, charts: &[BarChart]) -> Result<()> {
    font()?;
    let size = (450 * charts.len() as u32, 380);
    let mut buf = rgb_buffer(size)?;
    {
        let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| plot_error(path, e))?;
        let areas = root.split_evenly((1, charts.len()));
        for (area, (title, y_label, values)) in areas.iter().zip(charts) {
            let top = values.iter().map(|v| v.1).fold(0.0f64, f64::max).max(1e-9) * 1.15;
            let n = values.len();
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 20))
                .margin(10)
                .x_label_area_size(35)
                .y_label_area_size(65)
                .build_cartesian_2d(0.0..n as f64, 0.0..top)
                .map_err(|e| plot_error(path, e))?;
            let names: Vec<String> = values.iter().map(|v| v.0.clone()).collect();
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels(n * 2 + 1)
                .x_label_formatter(&|x| {
                    let i = (x - 0.5).round();
                    if (x - 0.5 - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < names.len() {
                        names[i as usize].clone()
                    } else {
                        String::new()
                    }
                })
                .y_desc(y_label.as_str())
                .draw()
                .map_err(|e| plot_error(path, e))?;
            chart
                .draw_series(values.iter().enumerate().map(|(i, (_, v))| {
                    let c = COLOURS[i % COLOURS.len()];
                    Rectangle::new([(i as f64 + 0.15, 0.0), (i as f64 + 0.85, *v)], c.filled())
                }))
                .map_err(|e| plot_error(path, e))?;
        }
        root.present().map_err(|e| plot_error(path, e))?;
    }
    write_png(path, size, buf)
}

/// A white RGB8 canvas of `size` for the bitmap backend (an error, not an abort, if it cannot be had).
fn rgb_buffer(size: (u32, u32)) -> Result<Vec<u8>> {
    let n = size.0 as usize * size.1 as usize * 3;
    let mut buf = Vec::new();
    buf.try_reserve_exact(n)
        .map_err(|_| Error::invalid("figure", format!("cannot allocate {n} bytes")))?;
    buf.resize(n, 255);
    Ok(buf)
}

/// Writes a drawn canvas as a PNG, atomically like every other output.
fn write_png(path: &Path, size: (u32, u32), data: Vec<u8>) -> Result<()> {
    let img = crate::image::Image {
        width: size.0,
        height: size.1,
        format: crate::image::PixelFormat::Rgb8,
        data,
    };
    crate::image::write_image(&img, path)
}
