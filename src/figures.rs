//! The paper's figures of a recorded flight, drawn with plotters into PNG and SVG files:
//! distances between every pair of agents (with the d_r and d_c lines), distances from each
//! agent to each obstacle, x-y snapshots at chosen times with the zones drawn, the formation
//! error, the commanded acceleration and the separation filter's change to the law's command
//! over the law phase.
//!
//! Text is set in DejaVu Sans, embedded in the binary (the `dejavu` crate), so that a fresh
//! machine without system fonts draws the same labels.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::flight_log::{FlightLog, LoggedTick};
use crate::metrics::{COLLISION_DISTANCE, FORMATION_TOLERANCE};
use crate::separation::FilterMode;

/// Why a figure could not be written.
#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    /// The output folder could not be made.
    #[error("{}: {source}", path.display())]
    Io {
        /// The folder.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Drawing or writing a figure failed.
    #[error("{}: {detail}", path.display())]
    Draw {
        /// The figure's file.
        path: PathBuf,
        /// Why.
        detail: String,
    },
    /// A snapshot time outside the recorded law phase.
    #[error(
        "{}: --at {t}: snapshot time {t} s is outside the recorded law phase (0 to {duration:.2} s)",
        path.display()
    )]
    SnapshotTime {
        /// The recording.
        path: PathBuf,
        /// The time asked for.
        t: f64,
        /// The law phase recorded.
        duration: f64,
    },
    /// Nothing to draw.
    #[error("{}: the recording has no law tick to draw", path.display())]
    Empty {
        /// The recording.
        path: PathBuf,
    },
}

const WIDTH: u32 = 1200;
const HEIGHT: u32 = 720;
/// Points per drawn curve at most; longer curves keep each bucket's extremes.
const MAX_POINTS: usize = 1500;
/// Above this many curves a figure draws them grey and the extreme in black, without legend.
const MAX_LEGEND: usize = 12;
const FONT: &str = "sans-serif";

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The bytes are a valid TrueType font: a failure would only lose the labels.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
    });
}

/// One curve, a point per tick (decimated when drawn).
struct Curve {
    label: String,
    color: RGBAColor,
    points: Vec<(f64, f64)>,
}

/// A labelled horizontal or vertical line.
struct Mark {
    label: String,
    color: RGBAColor,
    at: f64,
    vertical: bool,
}

/// A line chart over law time.
struct Chart {
    title: String,
    y_desc: String,
    curves: Vec<Curve>,
    marks: Vec<Mark>,
    /// Label of the black extreme curve drawn when there are too many curves for a legend.
    extreme: Option<(String, bool)>,
}

/// Keeps at most about `max` points: in each bucket the points with the smallest and largest
/// x and y, in order, so that no minimum, peak or turn is lost.
fn decimate(points: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    if points.len() <= max {
        return points.to_vec();
    }
    let bucket = points.len().div_ceil((max / 4).max(1));
    let mut out = Vec::with_capacity(max + 2);
    for chunk in points.chunks(bucket) {
        let arg = |key: &dyn Fn(&(f64, f64)) -> f64, most: bool| {
            let mut best = 0;
            for (k, p) in chunk.iter().enumerate() {
                let (a, b) = (key(p), key(&chunk[best]));
                if (most && a > b) || (!most && a < b) {
                    best = k;
                }
            }
            best
        };
        let mut keep = [
            arg(&|p| p.0, false),
            arg(&|p| p.0, true),
            arg(&|p| p.1, false),
            arg(&|p| p.1, true),
        ];
        keep.sort_unstable();
        let mut last = None;
        for k in keep {
            if last != Some(k) {
                out.push(chunk[k]);
                last = Some(k);
            }
        }
    }
    if let (Some(&last), Some(&end)) = (out.last(), points.last())
        && last != end
    {
        out.push(end);
    }
    out
}

/// The runs of a curve between its gaps (points whose y is not finite: an agent that was not
/// flying the law).
fn segments(points: &[(f64, f64)]) -> Vec<&[(f64, f64)]> {
    points
        .split(|p| !p.1.is_finite())
        .filter(|s| !s.is_empty())
        .collect()
}

/// Curve colours: the agents' (colours.rs), then plotters' 99-colour palette.
fn color(i: usize) -> RGBAColor {
    match crate::colours::AGENTS.get(i) {
        Some(&(r, g, b)) => RGBAColor(r, g, b, 1.0),
        None => Palette99::pick(i).to_rgba(),
    }
}

fn draw_err(path: &Path) -> impl Fn(String) -> FigureError + '_ {
    move |detail| FigureError::Draw {
        path: path.to_path_buf(),
        detail,
    }
}

/// Draws `chart` on `root`.
fn draw_chart<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    chart: &Chart,
    t_end: f64,
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let y_max = chart
        .curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.1))
        .chain(chart.marks.iter().filter(|m| !m.vertical).map(|m| m.at))
        .filter(|y| y.is_finite())
        .fold(0.0, f64::max);
    let y_max = if y_max > 0.0 { y_max * 1.08 } else { 1.0 };
    let x_max = if t_end > 0.0 { t_end } else { 1.0 };
    let mut c = ChartBuilder::on(root)
        .caption(&chart.title, (FONT, 28))
        .margin(20)
        .x_label_area_size(55)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..x_max, 0.0..y_max)
        .map_err(e)?;
    c.configure_mesh()
        .x_desc("law time (s)")
        .y_desc(chart.y_desc.as_str())
        .label_style((FONT, 16))
        .axis_desc_style((FONT, 18))
        .light_line_style(RGBAColor(0, 0, 0, 0.05))
        .draw()
        .map_err(e)?;
    let many = chart.curves.len() > MAX_LEGEND;
    for curve in &chart.curves {
        let style = if many {
            RGBAColor(150, 150, 150, 0.5).stroke_width(1)
        } else {
            curve.color.stroke_width(2)
        };
        // Grey background curves need less detail than a legend's.
        let budget = if many { MAX_POINTS / 5 } else { MAX_POINTS };
        for (k, run) in segments(&curve.points).into_iter().enumerate() {
            let s = c
                .draw_series(LineSeries::new(decimate(run, budget), style))
                .map_err(e)?;
            if !many && k == 0 {
                s.label(curve.label.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
            }
        }
    }
    if many && let Some((label, lowest)) = &chart.extreme {
        let k = chart
            .curves
            .iter()
            .map(|c| c.points.len())
            .min()
            .unwrap_or(0);
        let pick = |a: f64, b: f64| if *lowest { a.min(b) } else { a.max(b) };
        let start = if *lowest {
            f64::INFINITY
        } else {
            f64::NEG_INFINITY
        };
        // The curves share their time stamps (one per tick). A gap (NaN) in one curve does
        // not count; a tick where every curve has one is a gap.
        let env: Vec<(f64, f64)> = (0..k)
            .map(|j| {
                let y = chart
                    .curves
                    .iter()
                    .map(|c| c.points[j].1)
                    .filter(|y| y.is_finite())
                    .fold(start, pick);
                let y = if y.is_finite() { y } else { f64::NAN };
                (chart.curves[0].points[j].0, y)
            })
            .collect();
        let style = BLACK.stroke_width(2);
        for (k, run) in segments(&env).into_iter().enumerate() {
            let s = c
                .draw_series(LineSeries::new(decimate(run, MAX_POINTS), style))
                .map_err(e)?;
            if k == 0 {
                s.label(label.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
            }
        }
    }
    for m in &chart.marks {
        let style = m.color.stroke_width(2);
        let line = if m.vertical {
            vec![(m.at, 0.0), (m.at, y_max)]
        } else {
            vec![(0.0, m.at), (x_max, m.at)]
        };
        c.draw_series(DashedLineSeries::new(line, 10, 6, style))
            .map_err(e)?
            .label(m.label.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
    }
    c.configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.5))
        .label_font((FONT, 15))
        .draw()
        .map_err(e)?;
    root.present().map_err(e)
}

/// The x-y snapshots: one panel per time.
struct Snapshots<'a> {
    log: &'a FlightLog,
    /// Tick indices.
    ticks: Vec<usize>,
}

/// Points of a circle of radius `r` (metres) around `c`.
fn circle(c: &Vector3<f64>, r: f64) -> Vec<(f64, f64)> {
    (0..=72)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 72.0;
            (c.x + r * a.cos(), c.y + r * a.sin())
        })
        .collect()
}

fn draw_snapshots<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    s: &Snapshots<'_>,
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let log = s.log;
    let law = &log.mission.law;
    let n = law.drones();
    let root = root
        .titled(
            "Positions in the x-y plane (solid circle: d_r, dashed: d_c; x: formation spot)",
            (FONT, 24),
        )
        .map_err(e)?;
    // One box for every panel: every recorded position and spot, plus the zones.
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    let reach = law.zones().max_d_c();
    for tick in &log.ticks {
        for p in tick
            .states
            .iter()
            .map(|d| d.p)
            .chain(tick.obstacles.iter().copied())
        {
            x0 = x0.min(p.x);
            x1 = x1.max(p.x);
            y0 = y0.min(p.y);
            y1 = y1.max(p.y);
        }
    }
    for &k in &s.ticks {
        for i in 0..n {
            let p = law.spot(i, log.ticks[k].t);
            x0 = x0.min(p.x);
            x1 = x1.max(p.x);
            y0 = y0.min(p.y);
            y1 = y1.max(p.y);
        }
    }
    let (x0, x1, y0, y1) = (x0 - reach, x1 + reach, y0 - reach, y1 + reach);
    let panels = s.ticks.len().max(1);
    let cols = panels.min(3);
    let rows = panels.div_ceil(cols);
    let areas = root.split_evenly((rows, cols));
    for (area, &k) in areas.iter().zip(&s.ticks) {
        let tick = &log.ticks[k];
        // Equal scales on x and y: widen the shorter side to the panel's aspect.
        let (w, h) = area.dim_in_pixel();
        let (w, h) = ((w as f64 - 70.0).max(1.0), (h as f64 - 70.0).max(1.0));
        let (mut ax0, mut ax1, mut ay0, mut ay1) = (x0, x1, y0, y1);
        let (sx, sy) = ((ax1 - ax0) / w, (ay1 - ay0) / h);
        if sx > sy {
            let grow = (sx * h - (ay1 - ay0)) / 2.0;
            ay0 -= grow;
            ay1 += grow;
        } else {
            let grow = (sy * w - (ax1 - ax0)) / 2.0;
            ax0 -= grow;
            ax1 += grow;
        }
        let mut c = ChartBuilder::on(area)
            .caption(format!("t = {:.2} s", tick.t), (FONT, 18))
            .margin(8)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(ax0..ax1, ay0..ay1)
            .map_err(e)?;
        c.configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .label_style((FONT, 12))
            .axis_desc_style((FONT, 13))
            .light_line_style(RGBAColor(0, 0, 0, 0.04))
            .draw()
            .map_err(e)?;
        // Trails up to this tick.
        for i in 0..n {
            let trail: Vec<(f64, f64)> = log.ticks[..=k]
                .iter()
                .map(|t| (t.states[i].p.x, t.states[i].p.y))
                .collect();
            c.draw_series(LineSeries::new(
                decimate(&trail, 400),
                color(i).mix(0.45).stroke_width(1),
            ))
            .map_err(e)?;
        }
        for (j, o) in tick.obstacles.iter().enumerate() {
            let z = law.zones().get(0, n + j);
            c.draw_series(LineSeries::new(circle(o, z.d_r), BLACK.stroke_width(1)))
                .map_err(e)?;
            c.draw_series(DashedLineSeries::new(
                circle(o, z.d_c),
                6,
                4,
                BLACK.mix(0.6).stroke_width(1),
            ))
            .map_err(e)?;
            c.draw_series(std::iter::once(Circle::new((o.x, o.y), 5, BLACK.filled())))
                .map_err(e)?;
            c.draw_series(std::iter::once(
                EmptyElement::at((o.x, o.y))
                    + Text::new(log.mission.obstacles[j].name.clone(), (6, -16), (FONT, 13)),
            ))
            .map_err(e)?;
        }
        for i in 0..n {
            let p = tick.states[i].p;
            let z = law.zones().get(i, if n > 1 { (i + 1) % n } else { 0 });
            c.draw_series(LineSeries::new(
                circle(&p, z.d_r),
                color(i).mix(0.8).stroke_width(1),
            ))
            .map_err(e)?;
            let spot = law.spot(i, tick.t);
            c.draw_series(std::iter::once(Cross::new(
                (spot.x, spot.y),
                5,
                color(i).stroke_width(2),
            )))
            .map_err(e)?;
            c.draw_series(std::iter::once(Circle::new(
                (p.x, p.y),
                4,
                color(i).filled(),
            )))
            .map_err(e)?;
            if n <= MAX_LEGEND {
                c.draw_series(std::iter::once(
                    EmptyElement::at((p.x, p.y))
                        + Text::new(log.names[i].clone(), (6, -16), (FONT, 13)),
                ))
                .map_err(e)?;
            }
        }
    }
    root.present().map_err(e)
}

enum Figure<'a> {
    Chart(Chart),
    Snapshots(Snapshots<'a>),
}

/// Writes `fig` as `<dir>/<stem>.png` and `<dir>/<stem>.svg`.
fn write(
    dir: &Path,
    stem: &str,
    fig: &Figure<'_>,
    t_end: f64,
) -> Result<Vec<PathBuf>, FigureError> {
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    {
        let root = BitMapBackend::new(&png, (WIDTH, HEIGHT)).into_drawing_area();
        match fig {
            Figure::Chart(c) => draw_chart(&root, c, t_end),
            Figure::Snapshots(s) => draw_snapshots(&root, s),
        }
        .map_err(draw_err(&png))?;
    }
    {
        let root = SVGBackend::new(&svg, (WIDTH, HEIGHT)).into_drawing_area();
        match fig {
            Figure::Chart(c) => draw_chart(&root, c, t_end),
            Figure::Snapshots(s) => draw_snapshots(&root, s),
        }
        .map_err(draw_err(&svg))?;
    }
    Ok(vec![png, svg])
}

/// The snapshot times used when none are asked for: six, evenly over the recorded law phase.
pub fn default_snapshot_times(log: &FlightLog) -> Vec<f64> {
    let (t0, t1) = match (log.ticks.first(), log.ticks.last()) {
        (Some(a), Some(b)) => (a.t, b.t),
        _ => (0.0, 0.0),
    };
    (0..6).map(|k| t0 + (t1 - t0) * k as f64 / 5.0).collect()
}

/// One curve per agent of `f(tick, agent)`, with a gap wherever the agent was not flying the
/// law.
fn flying_curves(log: &FlightLog, f: impl Fn(&LoggedTick, usize) -> f64) -> Vec<Curve> {
    (0..log.names.len())
        .map(|i| Curve {
            label: log.names[i].clone(),
            color: color(i),
            points: log
                .ticks
                .iter()
                .map(|t| (t.t, if t.active[i] { f(t, i) } else { f64::NAN }))
                .collect(),
        })
        .collect()
}

/// The distinct (d_r, d_c) of the pairs `pairs` as labelled marks.
fn zone_marks(log: &FlightLog, pairs: impl Iterator<Item = (usize, usize)>) -> Vec<Mark> {
    let mut seen: Vec<(f64, f64)> = Vec::new();
    for (i, j) in pairs {
        let z = log.mission.law.zones().get(i, j);
        if !seen.contains(&(z.d_r, z.d_c)) {
            seen.push((z.d_r, z.d_c));
        }
    }
    let mut marks = Vec::new();
    for (d_r, d_c) in seen.into_iter().take(3) {
        marks.push(Mark {
            label: format!("d_r = {d_r:.2} m (risky)"),
            color: RGBAColor(214, 39, 40, 1.0),
            at: d_r,
            vertical: false,
        });
        marks.push(Mark {
            label: format!("d_c = {d_c:.2} m (cautionary)"),
            color: RGBAColor(110, 110, 110, 1.0),
            at: d_c,
            vertical: false,
        });
    }
    marks
}

/// The separation filter's `min_distance` as a mark, None when the filter is off.
fn min_distance_mark(log: &FlightLog) -> Option<Mark> {
    let s = &log.mission.separation;
    if s.mode == FilterMode::Off {
        return None;
    }
    // The filter measures vertical distances divided by z_scale; the figure's are plain.
    let scaled = if s.z_scale != 1.0 {
        format!(", z counted / {}", s.z_scale)
    } else {
        String::new()
    };
    Some(Mark {
        label: format!(
            "min_distance {:.2} m ({} filter{scaled})",
            s.min_distance,
            s.mode.name()
        ),
        color: RGBAColor(20, 30, 120, 1.0),
        at: s.min_distance,
        vertical: false,
    })
}

/// The separation filter's change to the law's command, |u_filter - u_law| of each flying
/// agent (zero throughout when the filter is off: it sends the law's commands).
fn filter_intervention(log: &FlightLog) -> Chart {
    let mode = log.mission.separation.mode;
    let title = if mode == FilterMode::Off {
        "Separation filter off: |u_filter - u_law| = 0, the law's commands were sent".into()
    } else {
        format!(
            "Separation filter's change to the law's command: |u_filter - u_law| ({})",
            mode.name()
        )
    };
    Chart {
        title,
        y_desc: "|u_filter - u_law| (m/s^2)".into(),
        curves: flying_curves(log, |t, i| (t.u_filter[i] - t.u_law[i]).norm()),
        marks: Vec::new(),
        extreme: Some((format!("largest of {} agents", log.names.len()), false)),
    }
}

/// Draws every figure of `log` into `dir` (made if missing), with x-y snapshots at the law
/// times `at` (the nearest recorded tick each). Returns the files written.
pub fn write_figures(log: &FlightLog, dir: &Path, at: &[f64]) -> Result<Vec<PathBuf>, FigureError> {
    register_font();
    let (Some(first), Some(last)) = (log.ticks.first(), log.ticks.last()) else {
        return Err(FigureError::Empty {
            path: log.path.clone(),
        });
    };
    let t_end = last.t;
    for &t in at {
        if !(t >= first.t - 1e-9 && t <= t_end + 1e-9) {
            return Err(FigureError::SnapshotTime {
                path: log.path.clone(),
                t,
                duration: t_end,
            });
        }
    }
    std::fs::create_dir_all(dir).map_err(|source| FigureError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let law = &log.mission.law;
    let (n, m) = (law.drones(), law.obstacles());
    let series = |f: &dyn Fn(&LoggedTick) -> f64| -> Vec<(f64, f64)> {
        log.ticks.iter().map(|t| (t.t, f(t))).collect()
    };
    let mut files = Vec::new();

    // Pair distances.
    let pairs: Vec<(usize, usize)> = (0..n)
        .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
        .collect();
    // With a single agent there is no pair to draw.
    if !pairs.is_empty() {
        let mut marks = zone_marks(log, pairs.iter().copied());
        marks.push(Mark {
            label: format!("{COLLISION_DISTANCE:.2} m: Crazyflies touch"),
            color: RGBAColor(0, 0, 0, 1.0),
            at: COLLISION_DISTANCE,
            vertical: false,
        });
        marks.extend(min_distance_mark(log));
        let chart = Chart {
            title: "Distance between every pair of agents".into(),
            y_desc: "distance (m)".into(),
            curves: pairs
                .iter()
                .enumerate()
                .map(|(k, &(i, j))| Curve {
                    label: format!("{} - {}", log.names[i], log.names[j]),
                    color: color(k),
                    points: series(&|t| (t.states[i].p - t.states[j].p).norm()),
                })
                .collect(),
            marks,
            extreme: Some((format!("smallest of {} pairs", pairs.len()), true)),
        };
        files.extend(write(dir, "pair_distances", &Figure::Chart(chart), t_end)?);
    }

    // Agent to obstacle distances.
    if m > 0 {
        let pairs: Vec<(usize, usize)> = (0..n).flat_map(|i| (0..m).map(move |j| (i, j))).collect();
        let chart = Chart {
            title: "Distance from each agent to the obstacles".into(),
            y_desc: "distance (m)".into(),
            curves: pairs
                .iter()
                .enumerate()
                .map(|(k, &(i, j))| Curve {
                    label: format!("{} - {}", log.names[i], log.mission.obstacles[j].name),
                    color: color(k),
                    points: series(&|t| (t.states[i].p - t.obstacles[j]).norm()),
                })
                .collect(),
            marks: zone_marks(log, pairs.iter().map(|&(i, j)| (i, n + j))),
            extreme: Some((
                format!("smallest of {} agent-obstacle pairs", pairs.len()),
                true,
            )),
        };
        files.extend(write(
            dir,
            "obstacle_distances",
            &Figure::Chart(chart),
            t_end,
        )?);
    }

    // Snapshots.
    let ticks: Vec<usize> = at
        .iter()
        .map(|&t| {
            log.ticks
                .iter()
                .enumerate()
                .min_by(|a, b| (a.1.t - t).abs().total_cmp(&(b.1.t - t).abs()))
                .map_or(0, |(k, _)| k)
        })
        .collect();
    files.extend(write(
        dir,
        "snapshots",
        &Figure::Snapshots(Snapshots { log, ticks }),
        t_end,
    )?);

    // Formation error.
    let report = crate::report::report_of(log);
    let mut marks = vec![Mark {
        label: format!("tolerance {FORMATION_TOLERANCE:.2} m"),
        color: RGBAColor(214, 39, 40, 1.0),
        at: FORMATION_TOLERANCE,
        vertical: false,
    }];
    if let Some(t) = report.metrics.formation_time_s {
        marks.push(Mark {
            label: format!("in formation at {t:.2} s"),
            color: RGBAColor(0, 0, 0, 0.7),
            at: t,
            vertical: true,
        });
    }
    let chart = Chart {
        title: "Formation error: distance of each flying agent from its spot".into(),
        y_desc: "error (m)".into(),
        curves: flying_curves(log, |t, i| (t.states[i].p - law.spot(i, t.t)).norm()),
        marks,
        extreme: Some((format!("largest of {n} agents"), false)),
    };
    files.extend(write(dir, "formation_error", &Figure::Chart(chart), t_end)?);

    // Commanded acceleration.
    let chart = Chart {
        title: "Commanded acceleration sent: |u|, u = u_c + u_f within the Crazyflie's limits"
            .into(),
        y_desc: "acceleration (m/s^2)".into(),
        curves: flying_curves(log, |t, i| t.commands[i].u.norm()),
        marks: Vec::new(),
        extreme: Some((format!("largest of {n} agents"), false)),
    };
    files.extend(write(
        dir,
        "commanded_acceleration",
        &Figure::Chart(chart),
        t_end,
    )?);

    // The separation filter's change to the law's command.
    files.extend(write(
        dir,
        "filter_intervention",
        &Figure::Chart(filter_intervention(log)),
        t_end,
    )?);
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_the_extremes() {
        let pts: Vec<(f64, f64)> = (0..10_000)
            .map(|k| (k as f64, if k == 4321 { -5.0 } else { (k as f64).sin() }))
            .collect();
        let d = decimate(&pts, 500);
        assert!(d.len() <= 502, "{}", d.len());
        assert!(d.contains(&(4321.0, -5.0)));
        assert_eq!(d.last(), pts.last());
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0));
        let short = decimate(&pts[..10], 500);
        assert_eq!(short, pts[..10].to_vec());
        // A trail: x turns back at k = 7000 (an overshoot); the turn survives.
        let trail: Vec<(f64, f64)> = (0..10_000)
            .map(|k| {
                let x = if k <= 7000 {
                    k as f64
                } else {
                    14_000.0 - k as f64
                };
                (x * 1e-3, 0.0)
            })
            .collect();
        assert!(decimate(&trail, 500).contains(&(7.0, 0.0)));
    }

    #[test]
    fn gaps_split_a_curve() {
        let pts = [
            (0.0, 1.0),
            (1.0, f64::NAN),
            (2.0, 2.0),
            (3.0, 3.0),
            (4.0, f64::NAN),
            (5.0, f64::NAN),
        ];
        let runs = segments(&pts);
        assert_eq!(runs, vec![&pts[0..1], &pts[2..4]]);
        assert!(segments(&[(0.0, f64::NAN)]).is_empty());
    }

    /// The paper mission with `ticks` law ticks, every agent on its spot; from tick 2 on the
    /// filter moves cf2's command by 0.5 m/s^2, and cf3 stops flying at tick 3.
    fn paper_log(mode: FilterMode, ticks: usize) -> FlightLog {
        use crate::flight_log::LoggedSeparation;
        use crate::law::{Command, DroneState};
        use crate::mission::Mission;
        use crate::separation::FilterStatus;
        let text = include_str!("../config/paper.toml");
        let mut mission = Mission::parse(text, Path::new("paper.toml")).unwrap();
        mission.separation.mode = mode;
        let law = &mission.law;
        let (n, m) = (law.drones(), law.obstacles());
        let ticks = (0..ticks)
            .map(|k| {
                let t = k as f64 * 0.5;
                let u_law: Vec<Vector3<f64>> =
                    (0..n).map(|_| Vector3::new(0.1, 0.0, 0.0)).collect();
                let mut u_filter = u_law.clone();
                if k >= 2 && mode != FilterMode::Off {
                    u_filter[1] += Vector3::new(0.0, 0.3, 0.4);
                }
                LoggedTick {
                    index: k,
                    t,
                    states: (0..n)
                        .map(|i| DroneState {
                            p: law.spot(i, t),
                            v: Vector3::zeros(),
                        })
                        .collect(),
                    active: (0..n).map(|i| !(i == 2 && k >= 3)).collect(),
                    obstacles: mission
                        .obstacles
                        .iter()
                        .map(|o| o.initial_position())
                        .collect(),
                    obstacle_velocities: vec![Vector3::zeros(); m],
                    spreads: Vec::new(),
                    commands: u_law
                        .iter()
                        .map(|&u| Command {
                            u,
                            ..Command::default()
                        })
                        .collect(),
                    u_filter,
                    u_law,
                    separation: LoggedSeparation {
                        status: if mode == FilterMode::Off {
                            FilterStatus::Off
                        } else {
                            FilterStatus::Clear
                        },
                        largest_change: 0.0,
                        slack: 0.0,
                        active: Vec::new(),
                    },
                }
            })
            .collect();
        let names = mission.drones.iter().map(|d| d.name.clone()).collect();
        FlightLog {
            path: PathBuf::from("paper.mcap"),
            mission,
            names,
            ticks,
            messages: 0,
            truncated: None,
            filter_revision: crate::separation::REVISION.to_string(),
        }
    }

    #[test]
    fn filter_intervention_is_the_change_of_each_flying_agent() {
        let log = paper_log(FilterMode::Centralised, 5);
        let chart = filter_intervention(&log);
        assert!(chart.title.contains("centralised"), "{}", chart.title);
        assert_eq!(chart.curves.len(), 4);
        let y = |i: usize| -> Vec<f64> { chart.curves[i].points.iter().map(|p| p.1).collect() };
        assert_eq!(y(0), vec![0.0; 5]);
        assert!(y(1)[..2].iter().all(|&v| v == 0.0));
        assert!(
            y(1)[2..].iter().all(|&v| (v - 0.5).abs() < 1e-12),
            "{:?}",
            y(1)
        );
        // cf3 stops flying at tick 3: a gap from there.
        assert!(y(2)[..3].iter().all(|v| v.is_finite()));
        assert!(y(2)[3..].iter().all(|v| v.is_nan()));
        assert_eq!(chart.curves[1].color, color(1));
        assert_eq!(chart.curves[1].label, "cf2");
        let mark = min_distance_mark(&log).unwrap();
        assert_eq!(mark.at, 0.25);
        assert!(
            mark.label.starts_with("min_distance 0.25 m"),
            "{}",
            mark.label
        );

        let off = paper_log(FilterMode::Off, 5);
        let chart = filter_intervention(&off);
        assert!(chart.title.contains("filter off"), "{}", chart.title);
        assert!(
            chart
                .curves
                .iter()
                .flat_map(|c| &c.points)
                .all(|p| p.1 == 0.0 || p.1.is_nan())
        );
        assert!(min_distance_mark(&off).is_none());
    }

    #[test]
    fn write_figures_lists_the_filter_intervention() {
        for mode in [FilterMode::Centralised, FilterMode::Off] {
            let log = paper_log(mode, 5);
            let dir = std::env::temp_dir().join(format!(
                "cfbridge-figures-{}-{}",
                mode.name(),
                std::process::id()
            ));
            let files = write_figures(&log, &dir, &[0.0, 2.0]).unwrap();
            assert_eq!(files.len(), 12, "{files:?}");
            for ext in ["png", "svg"] {
                let f = dir.join(format!("filter_intervention.{ext}"));
                assert!(files.contains(&f), "{files:?}");
                assert!(f.is_file(), "{}", f.display());
            }
            let svg = std::fs::read_to_string(dir.join("filter_intervention.svg")).unwrap();
            assert!(svg.contains("|u_filter - u_law| (m/s^2)"));
            assert_eq!(
                svg.contains("Separation filter off"),
                mode == FilterMode::Off
            );
            let pairs = std::fs::read_to_string(dir.join("pair_distances.svg")).unwrap();
            assert!(pairs.contains("d_r = 0.40 m") && pairs.contains("Crazyflies touch"));
            assert_eq!(
                pairs.contains("min_distance 0.25 m"),
                mode != FilterMode::Off
            );
            let _ = std::fs::remove_dir_all(&dir);
        }
    }
}
