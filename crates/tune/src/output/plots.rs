//! SVG pictures of results (plotters): step responses against the reference
//! and its 2 % band, motor speeds against their limits, the Monte Carlo
//! envelope, and an optimiser's convergence. Each returns the SVG text, so a
//! caller writes it atomically; the same inputs give the same bytes.

use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use quadtune_sim::{Axis, Trajectory, Vehicle, idx};

use crate::metrics::BAND;

/// Picture size [px].
const SIZE: (u32, u32) = (800, 480);

/// Tick, axis and legend labels, in plotters' points: the SVG's text is
/// 12.1 px at the picture's own width (plotters writes 1/1.24 of them),
/// readable where a page or a report shows it at that width.
const LABEL_FONT: f64 = 15.0;

/// The title, in the same points (17.7 px).
const TITLE_FONT: f64 = 22.0;

/// Colours of the curves, in order (paper first).
const COLOURS: [RGBColor; 4] = [
    RGBColor(200, 60, 40),
    RGBColor(30, 100, 200),
    RGBColor(40, 150, 60),
    RGBColor(140, 80, 170),
];

fn unit(axis: Axis) -> &'static str {
    if axis == Axis::Altitude { "m" } else { "rad" }
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = 0.05 * (hi - lo).max(1e-9);
    (lo - pad, hi + pad)
}

type Result<T> = crate::error::Result<T>;

/// `points` (in time order) thinned for a picture of [`SIZE`] spanning `x`
/// and `y`: per pixel column the lowest and the highest point, in their
/// order (one, where they are less than a pixel row apart), and the first
/// and last points; then, of those, what [`simplify`] needs to stay within
/// half a pixel. A 10 s trajectory at 1 kHz keeps a few hundred of its
/// 10,001 points and draws the same line.
pub fn decimate(
    points: impl IntoIterator<Item = (f64, f64)>,
    x: (f64, f64),
    y: (f64, f64),
) -> Vec<(f64, f64)> {
    let columns = f64::from(SIZE.0);
    let row = (y.1 - y.0).abs() / f64::from(SIZE.1);
    let span = (x.1 - x.0).max(f64::MIN_POSITIVE);
    let column = |t: f64| {
        ((t - x.0) / span * columns)
            .floor()
            .clamp(0.0, columns - 1.0) as i64
    };
    let mut out: Vec<(f64, f64)> = Vec::new();
    let mut group: Vec<(f64, f64)> = Vec::new();
    let flush = |group: &mut Vec<(f64, f64)>, out: &mut Vec<(f64, f64)>| {
        let Some(&first) = group.first() else { return };
        let lo = group
            .iter()
            .copied()
            .fold(first, |a, b| if b.1 < a.1 { b } else { a });
        let hi = group
            .iter()
            .copied()
            .fold(first, |a, b| if b.1 > a.1 { b } else { a });
        if hi.1 - lo.1 < row {
            out.push(first);
        } else if lo.0 <= hi.0 {
            out.extend([lo, hi]);
        } else {
            out.extend([hi, lo]);
        }
        group.clear();
    };
    let mut last = None;
    for p in points {
        if group
            .last()
            .is_some_and(|q: &(f64, f64)| column(q.0) != column(p.0))
        {
            flush(&mut group, &mut out);
        }
        group.push(p);
        last = Some(p);
    }
    flush(&mut group, &mut out);
    if let Some(p) = last
        && out.last() != Some(&p)
    {
        out.push(p);
    }
    let scale = (columns / span, 1.0 / row.max(f64::MIN_POSITIVE));
    simplify(&out, scale, 0.5)
}

/// Douglas-Peucker: the points of `line` that keep every dropped point within
/// `tolerance` of the simplified line, distances measured in pixels
/// (`scale` = pixels per unit of x and of y). The ends are kept. Runs that
/// the picture draws as one straight stroke (a flat stretch, a steady ramp)
/// come down to their two ends.
fn simplify(line: &[(f64, f64)], scale: (f64, f64), tolerance: f64) -> Vec<(f64, f64)> {
    if line.len() < 3 {
        return line.to_vec();
    }
    let px = |p: (f64, f64)| (p.0 * scale.0, p.1 * scale.1);
    let mut keep = vec![false; line.len()];
    let (first, last) = (0, line.len() - 1);
    keep[first] = true;
    keep[last] = true;
    let mut spans = vec![(first, last)];
    while let Some((a, b)) = spans.pop() {
        let (pa, pb) = (px(line[a]), px(line[b]));
        let (dx, dy) = (pb.0 - pa.0, pb.1 - pa.1);
        let length = dx.hypot(dy);
        let distance = |p: (f64, f64)| {
            let (ex, ey) = (p.0 - pa.0, p.1 - pa.1);
            if length > 0.0 {
                (ex * dy - ey * dx).abs() / length
            } else {
                ex.hypot(ey)
            }
        };
        let farthest = (a + 1..b)
            .map(|i| (i, distance(px(line[i]))))
            .max_by(|u, v| u.1.total_cmp(&v.1));
        if let Some((i, d)) = farthest
            && d > tolerance
        {
            keep[i] = true;
            spans.extend([(a, i), (i, b)]);
        }
    }
    line.iter()
        .zip(keep)
        .filter_map(|(&p, k)| k.then_some(p))
        .collect()
}

/// A chart on linear axes: draws the frame, lets `body` add the series, then
/// the legend at `legend`; returns the SVG.
fn linear_chart(
    title: &str,
    x: (f64, f64),
    y: (f64, f64),
    labels: (&str, &str),
    legend: SeriesLabelPosition,
    body: impl FnOnce(
        &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    ) -> Result<()>,
) -> Result<String> {
    chart(title, x, y.0..y.1, labels, Some(legend), body)
}

/// The frame every picture shares, with a linear x axis and any y axis
/// (linear or log): title, mesh and axis labels, then `body`'s series, then
/// the legend at `legend` if there is one; returns the SVG.
fn chart<Y>(
    title: &str,
    x: (f64, f64),
    y: Y,
    labels: (&str, &str),
    legend: Option<SeriesLabelPosition>,
    body: impl FnOnce(
        &mut ChartContext<'_, SVGBackend<'_>, Cartesian2d<RangedCoordf64, Y::CoordDescType>>,
    ) -> Result<()>,
) -> Result<String>
where
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", TITLE_FONT))
            .margin(12)
            .x_label_area_size(48)
            .y_label_area_size(80)
            .build_cartesian_2d(x.0..x.1, y)
            .map_err(err)?;
        chart
            .configure_mesh()
            .max_light_lines(1)
            .label_style(("sans-serif", LABEL_FONT))
            .axis_desc_style(("sans-serif", LABEL_FONT))
            .x_label_formatter(&|v| tick(*v))
            .y_label_formatter(&|v| tick(*v))
            .x_desc(labels.0)
            .y_desc(labels.1)
            .draw()
            .map_err(err)?;
        body(&mut chart)?;
        if let Some(position) = legend {
            chart
                .configure_series_labels()
                .label_font(("sans-serif", LABEL_FONT))
                .position(position)
                .background_style(WHITE.mix(0.9))
                .border_style(BLACK)
                .draw()
                .map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// A tick label: whole numbers without a decimal point, others to at most
/// four decimals, trailing zeros dropped.
fn tick(v: f64) -> String {
    if v == v.round() && v.abs() < 1e15 {
        format!("{v:.0}")
    } else {
        let s = format!("{v:.4}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

fn err<E: std::fmt::Debug>(e: E) -> crate::error::Error {
    crate::error::Error::Plot(format!("{e:?}"))
}

/// The response of `axis` in each trajectory (label, trajectory), with the
/// reference and the 2 % band around the step's target `r`.
pub fn step_response(
    title: &str,
    axis: Axis,
    r: f64,
    series: &[(&str, &Trajectory)],
) -> Result<String> {
    response_chart(title, axis, r, BAND * r.abs(), true, series)
}

/// The deviation of `axis` from its hover reference (0) in each trajectory
/// of a regulation case, with the recovery band of +/- 2 % of `scale`.
pub fn regulation_response(
    title: &str,
    axis: Axis,
    scale: f64,
    series: &[(&str, &Trajectory)],
) -> Result<String> {
    response_chart(title, axis, 0.0, BAND * scale.abs(), false, series)
}

/// `axis` in each trajectory, with the band `centre +/- band` and, if
/// `reference`, the reference of the first trajectory.
fn response_chart(
    title: &str,
    axis: Axis,
    centre: f64,
    band: f64,
    reference: bool,
    series: &[(&str, &Trajectory)],
) -> Result<String> {
    let k = axis.state_index();
    let t_end = series
        .iter()
        .filter_map(|(_, t)| t.rows.last())
        .map(|r| r.t)
        .fold(0.0, f64::max)
        .max(1e-3);
    let y = range(
        series
            .iter()
            .flat_map(|(_, t)| t.rows.iter().map(move |row| row.state[k]))
            .chain([0.0, centre + 1.5 * band, centre - 1.5 * band]),
    );
    let y_desc = format!("{axis} [{}]", unit(axis));
    linear_chart(
        title,
        (0.0, t_end),
        y,
        ("time [s]", &y_desc),
        SeriesLabelPosition::LowerRight,
        |chart| {
            for (edge, label) in [(centre + band, Some("2 % band")), (centre - band, None)] {
                let s = chart
                    .draw_series(LineSeries::new(
                        [(0.0, edge), (t_end, edge)],
                        BLACK.mix(0.35),
                    ))
                    .map_err(err)?;
                if let Some(l) = label {
                    s.label(l).legend(|(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.35))
                    });
                }
            }
            if let Some((_, t)) = series.first().filter(|_| reference) {
                let reference = decimate(
                    t.rows
                        .iter()
                        .map(|row| (row.t, row.reference[axis.index()])),
                    (0.0, t_end),
                    y,
                );
                chart
                    .draw_series(LineSeries::new(reference, BLACK.stroke_width(1)))
                    .map_err(err)?
                    .label("reference")
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
            }
            for (i, (label, t)) in series.iter().enumerate() {
                let colour = COLOURS[i % COLOURS.len()];
                chart
                    .draw_series(LineSeries::new(
                        decimate(
                            t.rows.iter().map(|row| (row.t, row.state[k])),
                            (0.0, t_end),
                            y,
                        ),
                        colour.stroke_width(2),
                    ))
                    .map_err(err)?
                    .label(*label)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                    });
            }
            Ok(())
        },
    )
}

/// One axis's robustness/performance front: J_step and J_reg of the gains
/// tuned under each Ms limit against their Ms, the paper gains marked.
/// `points` are (Ms, J_step, J_reg); `paper` likewise.
pub fn front(title: &str, points: &[(f64, f64, f64)], paper: (f64, f64, f64)) -> Result<String> {
    let mut sorted = points.to_vec();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    let all = || sorted.iter().chain(std::iter::once(&paper));
    let x = range(all().map(|p| p.0));
    let y = range(all().flat_map(|p| [p.1, p.2]).chain([0.0]));
    linear_chart(
        title,
        x,
        y,
        ("Ms (worst over the draws)", "cost [s]"),
        SeriesLabelPosition::UpperMiddle,
        |chart| {
            type Pick = fn(&(f64, f64, f64)) -> f64;
            let series: [(&str, Pick); 2] = [("J_step, tuned", |p| p.1), ("J_reg, tuned", |p| p.2)];
            for (i, (label, pick)) in series.into_iter().enumerate() {
                let colour = COLOURS[1 + i];
                let line: Vec<(f64, f64)> = sorted.iter().map(|p| (p.0, pick(p))).collect();
                chart
                    .draw_series(LineSeries::new(line.clone(), colour.stroke_width(2)))
                    .map_err(err)?
                    .label(label)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                    });
                chart
                    .draw_series(line.into_iter().map(|p| Circle::new(p, 4, colour.filled())))
                    .map_err(err)?;
                let marker = (paper.0, pick(&paper));
                let drawn = chart
                    .draw_series(std::iter::once(Cross::new(
                        marker,
                        7,
                        COLOURS[0].stroke_width(3),
                    )))
                    .map_err(err)?;
                if i == 0 {
                    drawn
                        .label("paper gains (x)")
                        .legend(|(x, y)| Cross::new((x + 10, y), 5, COLOURS[0].stroke_width(2)));
                }
            }
            Ok(())
        },
    )
}

/// The four rotor speeds of `t` with the vehicle's Omega_min and Omega_max.
pub fn motor_speeds(title: &str, t: &Trajectory, vehicle: &Vehicle) -> Result<String> {
    let t_end = t.rows.last().map_or(1.0, |r| r.t);
    let y = range(
        t.rows
            .iter()
            .flat_map(|r| r.state[idx::OMEGA..idx::OMEGA + 4].iter().copied())
            .chain([vehicle.omega_min_rad_s, vehicle.omega_max_rad_s]),
    );
    linear_chart(
        title,
        (0.0, t_end),
        y,
        ("time [s]", "rotor speed [rad/s]"),
        SeriesLabelPosition::UpperRight,
        |chart| {
            for (limit, label) in [
                (vehicle.omega_max_rad_s, "Omega_max"),
                (vehicle.omega_min_rad_s, "Omega_min"),
            ] {
                chart
                    .draw_series(LineSeries::new(
                        [(0.0, limit), (t_end, limit)],
                        BLACK.mix(0.5).stroke_width(2),
                    ))
                    .map_err(err)?
                    .label(label)
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.5)));
            }
            for (m, &colour) in COLOURS.iter().enumerate() {
                chart
                    .draw_series(LineSeries::new(
                        decimate(
                            t.rows.iter().map(|r| (r.t, r.state[idx::OMEGA + m])),
                            (0.0, t_end),
                            y,
                        ),
                        colour,
                    ))
                    .map_err(err)?
                    .label(format!("omega{}", m + 1))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
            }
            Ok(())
        },
    )
}

/// The band between the lowest and highest response of `axis` over Monte
/// Carlo draws (all sampled at the same times), with the nominal response.
pub fn envelope(
    title: &str,
    axis: Axis,
    nominal: &Trajectory,
    draws: &[Trajectory],
) -> Result<String> {
    let k = axis.state_index();
    let n = draws.iter().map(|d| d.rows.len()).min().unwrap_or(0);
    let extreme = |pick: fn(f64, f64) -> f64, start: f64| -> Vec<(f64, f64)> {
        (0..n)
            .map(|i| {
                (
                    draws[0].rows[i].t,
                    draws.iter().map(|d| d.rows[i].state[k]).fold(start, pick),
                )
            })
            .collect()
    };
    let (lows, highs) = (
        extreme(f64::min, f64::INFINITY),
        extreme(f64::max, f64::NEG_INFINITY),
    );
    let t_end = lows.last().map_or(1.0, |p| p.0);
    let y = range(
        lows.iter()
            .chain(&highs)
            .map(|p| p.1)
            .chain(nominal.rows.iter().map(|r| r.state[k])),
    );
    let y_desc = format!("{axis} [{}]", unit(axis));
    linear_chart(
        title,
        (0.0, t_end),
        y,
        ("time [s]", &y_desc),
        SeriesLabelPosition::LowerRight,
        |chart| {
            let mut polygon = decimate(lows.iter().copied(), (0.0, t_end), y);
            polygon.extend(
                decimate(highs.iter().copied(), (0.0, t_end), y)
                    .into_iter()
                    .rev(),
            );
            chart
                .draw_series(std::iter::once(Polygon::new(
                    polygon,
                    COLOURS[1].mix(0.25).filled(),
                )))
                .map_err(err)?
                .label(format!("{} draws, min to max", draws.len()))
                .legend(|(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 20, y + 5)], COLOURS[1].mix(0.25).filled())
                });
            chart
                .draw_series(LineSeries::new(
                    decimate(
                        nominal.rows.iter().map(|r| (r.t, r.state[k])),
                        (0.0, t_end),
                        y,
                    ),
                    COLOURS[1].stroke_width(2),
                ))
                .map_err(err)?
                .label("nominal vehicle")
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], COLOURS[1].stroke_width(2))
                });
            Ok(())
        },
    )
}

/// Best objective against rollouts, log scale: one staircase for each phase
/// of the search (label, points), each on its own objective, so that no line
/// rises where the next phase starts scoring something else. The y axis
/// spans whole decades, so that every decade the curves cross is labelled.
pub fn convergence(title: &str, phases: &[(String, Vec<(f64, f64)>)]) -> Result<String> {
    let positive = |p: &&(f64, f64)| p.1 > 0.0 && p.1.is_finite();
    let points = || phases.iter().flat_map(|(_, ps)| ps.iter().filter(positive));
    let x_end = points().map(|p| p.0).fold(1.0, f64::max);
    let (lo, hi) = points().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
        (lo.min(p.1), hi.max(p.1))
    });
    let (lo, hi) = if lo.is_finite() {
        let (lo, hi) = (
            10f64.powf(lo.log10().floor()),
            10f64.powf(hi.log10().ceil()),
        );
        (lo, if hi > lo { hi } else { 10.0 * lo })
    } else {
        (0.1, 10.0)
    };
    chart(
        title,
        (0.0, x_end),
        (lo..hi).log_scale(),
        ("rollouts", "best objective"),
        Some(SeriesLabelPosition::UpperRight),
        |chart| {
            for (i, (stage, ps)) in phases.iter().enumerate() {
                let ps: Vec<(f64, f64)> = ps.iter().filter(positive).copied().collect();
                // Flat to the next improvement, then down to it.
                let mut stairs = Vec::with_capacity(2 * ps.len());
                for (k, &p) in ps.iter().enumerate() {
                    if k > 0 {
                        stairs.push((p.0, ps[k - 1].1));
                    }
                    stairs.push(p);
                }
                let colour = COLOURS[(i + 1) % COLOURS.len()];
                chart
                    .draw_series(LineSeries::new(stairs, colour.stroke_width(2)))
                    .map_err(err)?
                    .label(stage.as_str())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                    });
            }
            Ok(())
        },
    )
}

#[cfg(test)]
mod decimation_tests {
    use super::*;

    /// Pixel coordinates of a picture spanning `x` and `y`.
    fn pixels(x: (f64, f64), y: (f64, f64)) -> impl Fn((f64, f64)) -> (f64, f64) {
        move |p| {
            (
                (p.0 - x.0) / (x.1 - x.0) * f64::from(SIZE.0),
                (p.1 - y.0) / (y.1 - y.0) * f64::from(SIZE.1),
            )
        }
    }

    /// Distance [px] from `p` to the polyline `line`.
    fn distance_to(line: &[(f64, f64)], p: (f64, f64)) -> f64 {
        line.windows(2)
            .map(|w| {
                let (a, b) = (w[0], w[1]);
                let (dx, dy) = (b.0 - a.0, b.1 - a.1);
                let t = (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / (dx * dx + dy * dy).max(1e-300))
                    .clamp(0.0, 1.0);
                (p.0 - a.0 - t * dx).hypot(p.1 - a.1 - t * dy)
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// The thinned line keeps the ends, and passes within 1.5 px of every
    /// point of the original (a pixel column's extremes, then half a pixel
    /// of simplification): the same picture from a small part of the points.
    #[test]
    fn thinning_draws_the_same_line_from_few_points() {
        let n = 10_001;
        let points: Vec<(f64, f64)> = (0..n)
            .map(|k| {
                let t = k as f64 * 1e-3;
                (t, (7.0 * t).sin() + 0.3 * (91.0 * t).sin() * (-t).exp())
            })
            .collect();
        let (x, y) = ((0.0, 10.0), (-1.5, 1.5));
        let thin = decimate(points.iter().copied(), x, y);
        assert!(thin.len() < n / 10, "{}", thin.len());
        assert_eq!(thin.first(), points.first());
        assert_eq!(thin.last(), points.last());
        let px = pixels(x, y);
        let drawn: Vec<(f64, f64)> = thin.iter().map(|&p| px(p)).collect();
        let worst = points
            .iter()
            .map(|&p| distance_to(&drawn, px(p)))
            .fold(0.0, f64::max);
        assert!(worst <= 1.5, "{worst} px");
    }

    /// A flat stretch then a steady ramp: three points draw it.
    #[test]
    fn straight_runs_come_down_to_their_ends() {
        let points: Vec<(f64, f64)> = (0..=10_000)
            .map(|k| {
                let t = k as f64 * 1e-3;
                (t, if t < 5.0 { 0.2 } else { 0.2 + 0.1 * (t - 5.0) })
            })
            .collect();
        let thin = decimate(points.iter().copied(), (0.0, 10.0), (0.0, 1.0));
        assert_eq!(thin.len(), 3, "{thin:?}");
        assert_eq!(thin[0], points[0]);
        assert!((thin[1].0 - 5.0).abs() < 0.02, "{thin:?}");
        assert_eq!(thin[2], points[10_000]);
    }
}
