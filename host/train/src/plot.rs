//! The training-curve picture, and the embedded font every `hestia` picture uses (no
//! system fonts on a Pi or a CI runner).

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::drawing::DrawingAreaErrorKind;
use plotters::prelude::*;
use plotters::style::FontStyle;

static FONT: Once = Once::new();

/// Registers the embedded DejaVu font under "sans-serif" (once per process).
pub fn register_font() {
    FONT.call_once(|| {
        // A failure here only loses the labels; the curves are still drawn.
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}

/// The drawing area of a picture [`write_png`] draws.
pub type Picture<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Why a picture was not drawn or not written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// plotters refused to draw (a bad range, a font it cannot lay out).
    #[error("drawing: {0}")]
    Draw(String),
    /// The PNG could not be created, encoded or written.
    #[error(transparent)]
    Write(#[from] hestia_reconstruct::picture::PngError),
}

/// The bitmap backend's own error (plotters does not re-export its name).
type BitMapError = <BitMapBackend<'static> as DrawingBackend>::ErrorType;

impl From<DrawingAreaErrorKind<BitMapError>> for PlotError {
    fn from(e: DrawingAreaErrorKind<BitMapError>) -> Self {
        Self::Draw(e.to_string())
    }
}

/// What drawing a picture returns.
pub type Drawn = Result<(), PlotError>;

/// Draws a `width x height` picture on white with `draw`, then writes it to `path` as an
/// 8-bit RGB PNG. The pixels are encoded by `hestia_reconstruct::picture` (the one PNG
/// writer), not by plotters' encoder, which brings the `image` crate (and its decoders)
/// into every build for one PNG writer.
pub fn write_png(
    path: &Path,
    (width, height): (u32, u32),
    draw: impl FnOnce(&Picture<'_>) -> Drawn,
) -> Drawn {
    let mut rgb = vec![0u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        root.fill(&WHITE)?;
        draw(&root)?;
        root.present()?;
    }
    hestia_reconstruct::picture::write_png(
        path,
        width,
        height,
        hestia_reconstruct::picture::PngFormat::Rgb8,
        &rgb,
    )?;
    Ok(())
}

fn panel(area: &Picture<'_>, title: &str, xs: &[f64], ys: &[f64], colour: RGBColor) -> Drawn {
    let pts: Vec<(f64, f64)> = xs
        .iter()
        .zip(ys)
        .filter(|(_, y)| y.is_finite())
        .map(|(x, y)| (*x, *y))
        .collect();
    if pts.is_empty() {
        return Ok(());
    }
    let (x0, x1) = (
        pts[0].0,
        pts.last().map_or(1.0, |p| p.0).max(pts[0].0 + 1.0),
    );
    let (mut y0, mut y1) = pts
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p.1), b.max(p.1)));
    if y1 - y0 < 1e-9 {
        y0 -= 0.5;
        y1 += 0.5;
    }
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(56)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_desc("environment samples")
        .draw()?;
    chart.draw_series(LineSeries::new(pts, colour.stroke_width(2)))?;
    Ok(())
}

/// Writes the PNG: loss (top) and the final headline coverage of the episodes that ended in
/// each iteration (bottom), against samples; one value of each per curve row.
pub fn plot(path: &Path, samples: &[f64], loss: &[f64], coverage: &[f64]) -> Drawn {
    register_font();
    write_png(path, (800, 640), |root| {
        let (top, bottom) = root.split_vertically(320);
        panel(&top, "training loss", samples, loss, RED)?;
        panel(
            &bottom,
            "headline CR at episode end (0.25 m grid)",
            samples,
            coverage,
            BLUE,
        )?;
        Ok(())
    })
}

/// A chart of `f32` against `f32` on a bitmap: what every curve plot here draws on.
pub type Chart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf32, plotters::coord::types::RangedCoordf32>,
>;

/// Draws `points` as a 2 px line in `colour`, named `name` in the legend.
pub fn labelled_line<C: Color + Copy + 'static>(
    chart: &mut Chart<'_, '_>,
    points: impl IntoIterator<Item = (f32, f32)>,
    colour: C,
    name: String,
) -> Drawn {
    let style = colour.stroke_width(2);
    chart
        .draw_series(LineSeries::new(points, style))?
        .label(name)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
    Ok(())
}

/// The legend of the named lines, lower right, on a light box.
pub fn legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>) -> Drawn {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}
