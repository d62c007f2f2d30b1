//! The picture of one axis's fit, so that a person can judge it: the
//! logged rate against the model's, free-running on the held-out
//! segments (each laid end to end); and the frequency response from
//! torque to rate as the log shows it (Welch) against the model's, with
//! the coherence that says where the log's curve can be believed.

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::{AxisReport, Identification, model};

const SIZE: (u32, u32) = (900, 900);

/// Most points drawn of a held-out line.
const MAX_POINTS: usize = 300;

fn err<E: std::fmt::Debug>(e: E) -> String {
    format!("plot: {e:?}")
}

fn span(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-6);
    (lo - pad, hi + pad)
}

type Chart<'a, 'b> = ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn frame<'a, 'b>(
    area: &'a DrawingArea<SVGBackend<'b>, plotters::coord::Shift>,
    title: &str,
    x: (f64, f64),
    y: (f64, f64),
    labels: (&str, &str),
) -> Result<Chart<'a, 'b>, String> {
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(x.0..x.1, y.0..y.1)
        .map_err(err)?;
    // Axes and ticks without the grid: three panels of grid lines would be
    // a third of the file.
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(labels.0)
        .y_desc(labels.1)
        .draw()
        .map_err(err)?;
    Ok(chart)
}

/// A legend's key: a short line in `colour`.
fn key(colour: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new([(x, y), (x + 16, y)], colour)
}

/// The chart's legend, top right.
fn legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>) -> Result<(), String> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()
        .map_err(err)
}

/// The SVG of `axis`'s report within `found`.
pub fn axis_svg(found: &Identification, axis: &AxisReport) -> Result<String, String> {
    let mut svg = String::new();
    draw(&mut svg, found, axis)?;
    Ok(svg)
}

fn draw(svg: &mut String, found: &Identification, axis: &AxisReport) -> Result<(), String> {
    let ts = found.series.ts();
    let fit = axis.fit.as_ref().ok_or("no fit to draw")?;
    {
        let root = SVGBackend::with_string(svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let panels = root.split_evenly((3, 1));
        // Held-out segments end to end, on a time axis of their own, at
        // most MAX_POINTS a line (900 pixels wide; the file stays small).
        type Line = Vec<(f64, f64)>;
        let total: usize = fit.held_out.iter().map(Vec::len).sum();
        let stride = total.div_ceil(MAX_POINTS).max(1);
        let mut lines: Vec<(Line, Line)> = Vec::new();
        let mut t = 0.0;
        for seg in &fit.held_out {
            let (mut logged, mut model) = (Vec::new(), Vec::new());
            for (k, &(_, y, m)) in seg.iter().enumerate() {
                if k % stride == 0 || k + 1 == seg.len() {
                    logged.push((t, y));
                    model.push((t, m));
                }
                t += ts;
            }
            lines.push((logged, model));
        }
        let y = span(
            lines
                .iter()
                .flat_map(|(a, b)| a.iter().chain(b).map(|p| p.1)),
        );
        let mut chart = frame(
            &panels[0],
            &format!(
                "{}: held-out data, fit {:.1} % (E {:.1} rad/s^2, tau_m {:.1} ms, T_d {:.1} ms)",
                axis.axis,
                fit.fit_pct,
                fit.model.effectiveness,
                fit.model.tau_s * 1e3,
                fit.model.delay as f64 * ts * 1e3
            ),
            (0.0, t.max(ts)),
            y,
            ("held-out time [s]", "rate [rad/s]"),
        )?;
        for (i, (logged, model)) in lines.into_iter().enumerate() {
            let a = chart
                .draw_series(LineSeries::new(logged, BLACK.stroke_width(1)))
                .map_err(err)?;
            if i == 0 {
                a.label("logged").legend(key(BLACK));
            }
            let b = chart
                .draw_series(LineSeries::new(model, RED.stroke_width(2)))
                .map_err(err)?;
            if i == 0 {
                b.label("model").legend(key(RED));
            }
        }
        legend(&mut chart)?;
        let Some(frf) = &axis.frf else {
            drop(chart);
            return root.present().map_err(err);
        };
        // Magnitude in dB on log10 frequency.
        let gyro = model::GyroFilter::new(found.series.rate_hz, found.plant.filters.gyro_cutoff_hz);
        let lf = |hz: f64| hz.log10();
        let measured: Vec<(f64, f64)> = frf
            .hz
            .iter()
            .zip(&frf.response)
            .map(|(&f, h)| (lf(f), 20.0 * h.norm().max(1e-12).log10()))
            .collect();
        // The filter's zero at Nyquist would take the model's curve to
        // -inf: it is drawn down to 20 dB below the log's.
        let floor = measured.iter().map(|p| p.1).fold(f64::INFINITY, f64::min) - 20.0;
        let modelled: Vec<(f64, f64)> = frf
            .hz
            .iter()
            .map(|&f| {
                let h = model::response(&fit.model, &gyro, 2.0 * std::f64::consts::PI * f, ts);
                (lf(f), (20.0 * h.norm().max(1e-12).log10()).max(floor))
            })
            .collect();
        let x = (lf(frf.hz[0]), lf(*frf.hz.last().expect("bins")));
        let y = span(measured.iter().chain(&modelled).map(|p| p.1));
        let mut chart = frame(
            &panels[1],
            &format!("torque to rate, {} averages (Welch)", frf.averages),
            x,
            y,
            ("log10 frequency [Hz]", "|H| [dB]"),
        )?;
        chart
            .draw_series(LineSeries::new(measured, BLACK.stroke_width(1)))
            .map_err(err)?
            .label("log")
            .legend(key(BLACK));
        chart
            .draw_series(LineSeries::new(modelled, RED.stroke_width(2)))
            .map_err(err)?
            .label("model")
            .legend(key(RED));
        legend(&mut chart)?;
        let title = if frf.averages < crate::frf::MIN_AVERAGES {
            format!(
                "coherence (from {} averages: too few to read)",
                frf.averages
            )
        } else {
            "coherence".to_string()
        };
        let mut chart = frame(
            &panels[2],
            &title,
            x,
            (0.0, 1.05),
            ("log10 frequency [Hz]", "coherence"),
        )?;
        chart
            .draw_series(LineSeries::new(
                frf.hz.iter().zip(&frf.coherence).map(|(&f, &c)| (lf(f), c)),
                BLUE.stroke_width(1),
            ))
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(())
}
