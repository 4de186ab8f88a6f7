//! Line charts as PNG: the training learning curve and the evaluation's plots. Each chart has
//! a title, a legend naming its series, labelled axes with tick values at round numbers, and
//! linear or log-scale y; the numbers behind it are in the CSV written next to it.
//!
//! Drawn by hand on an RGB canvas ([`font`] for the text, [`png`] for the file) rather than with
//! a plotting crate: those bring image codecs and font stacks whose features rebuild burn.

pub mod font;
pub mod png;

const W: usize = 800;
const H: usize = 480;
/// Plot area: left of it the y tick values and label, below it the x ones, above it the title
/// and the legend.
const LEFT: usize = 96;
const RIGHT: usize = 24;
const TOP: usize = 64;
const BOTTOM: usize = 64;
/// Text size: image pixels per font pixel.
const TEXT: usize = 2;

const INK: [u8; 3] = [30, 30, 30];
const GRID: [u8; 3] = [220, 220, 220];
const MINOR_GRID: [u8; 3] = [240, 240, 240];

/// Training loss, or ours, in a chart (sRGB).
pub const BLUE: [u8; 3] = [31, 90, 200];
/// Validation, or a baseline (sRGB).
pub const ORANGE: [u8; 3] = [235, 120, 20];
/// Raw, unsmoothed values behind a smoothed line (sRGB).
pub const GREY: [u8; 3] = [185, 185, 185];

/// RGB image, row-major.
struct Canvas {
    pixels: Vec<[u8; 3]>,
}

impl Canvas {
    fn new() -> Self {
        Self {
            pixels: vec![[255; 3]; W * H],
        }
    }

    fn dot(&mut self, x: i64, y: i64, colour: [u8; 3]) {
        if (0..W as i64).contains(&x) && (0..H as i64).contains(&y) {
            self.pixels[y as usize * W + x as usize] = colour;
        }
    }

    fn line(&mut self, (x0, y0): (f64, f64), (x1, y1): (f64, f64), colour: [u8; 3]) {
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
        for i in 0..=n {
            let t = i as f64 / n as f64;
            self.dot(
                (x0 + t * (x1 - x0)).round() as i64,
                (y0 + t * (y1 - y0)).round() as i64,
                colour,
            );
        }
    }

    fn square(&mut self, (cx, cy): (i64, i64), half: i64, colour: [u8; 3]) {
        for dy in -half..=half {
            for dx in -half..=half {
                self.dot(cx + dx, cy + dy, colour);
            }
        }
    }

    fn text(&mut self, text: &str, at: (i64, i64), vertical: bool) {
        font::draw_text(text, at, TEXT, vertical, |x, y| self.dot(x, y, INK));
    }
}

const TEXT_H: i64 = (font::GLYPH_H * TEXT) as i64;

fn text_w(text: &str) -> i64 {
    font::text_width(text, TEXT) as i64
}

/// What a chart says besides its data.
pub struct Chart<'a> {
    /// Drawn centred above the plot.
    pub title: &'a str,
    /// Below the x axis.
    pub x_label: &'a str,
    /// Left of the y axis, reading upwards.
    pub y_label: &'a str,
    /// Logarithmic y axis (for losses over orders of magnitude); non-positive y are skipped.
    pub log_y: bool,
}

/// One line of a chart: its legend name, points (x, y), colour, and whether its points get
/// square markers.
#[derive(Clone)]
pub struct Series {
    /// Legend entry.
    pub name: String,
    /// (x, y) in data units, drawn joined in the given order.
    pub points: Vec<(f64, f64)>,
    /// sRGB.
    pub colour: [u8; 3],
    /// Square markers at the points (for few points, like the low-data sizes).
    pub markers: bool,
}

/// Round tick values covering [lo, hi]: steps of 1, 2 or 5 × 10^k, about `target` of them.
/// Returns the values and the decimals that print them exactly.
fn nice_ticks(lo: f64, hi: f64, target: usize) -> (Vec<f64>, usize) {
    let span = (hi - lo).abs().max(f64::MIN_POSITIVE);
    let raw = span / target.max(1) as f64;
    let power = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * power)
        .find(|&s| s >= raw)
        .unwrap_or(10.0 * power);
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    let first = (lo / step).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    let ticks = (first..=last).map(|k| k as f64 * step).collect();
    (ticks, decimals)
}

/// A tick value as the axis prints it: fixed decimals, or `1E-3` style beyond 1e5 or below
/// 1e-3.
fn tick_label(v: f64, decimals: usize) -> String {
    let a = v.abs();
    if v != 0.0 && !(1e-3..1e5).contains(&a) {
        let e = a.log10().floor() as i32;
        let m = v / 10f64.powi(e);
        if (m.abs() - 1.0).abs() < 1e-9 {
            format!("{}1E{e}", if v < 0.0 { "-" } else { "" })
        } else {
            format!("{m:.1}E{e}")
        }
    } else {
        format!("{v:.decimals$}")
    }
}

/// PNG of `series` on shared axes (x and y ranges cover every finite point; log-scale y skips
/// non-positive values). Grid lines at each power of ten (log) or at round values (linear).
pub fn line_chart_png(chart: &Chart, series: &[Series]) -> Vec<u8> {
    let log_y = chart.log_y;
    let fy = |v: f64| if log_y { v.log10() } else { v };
    let usable = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite() && (!log_y || p.1 > 0.0);
    let all: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().filter(usable).map(|&(x, y)| (x, fy(y))))
        .collect();
    let mut canvas = Canvas::new();
    let (mut x_lo, mut x_hi, mut lo, mut hi) = all.iter().fold(
        (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ),
        |(a, b, c, d), p| (a.min(p.0), b.max(p.0), c.min(p.1), d.max(p.1)),
    );
    if !lo.is_finite() {
        (x_lo, x_hi, lo, hi) = (0.0, 1.0, 0.0, 1.0);
    }
    if log_y {
        (lo, hi) = (lo.floor(), hi.ceil().max(lo.floor() + 1.0));
    } else {
        let pad = ((hi - lo) * 0.05).max(1e-9 * hi.abs().max(1.0));
        (lo, hi) = (lo - pad, hi + pad);
    }
    if x_hi <= x_lo {
        (x_lo, x_hi) = (x_lo - 0.5, x_lo + 0.5);
    }
    let (left, right) = (LEFT as f64, (W - RIGHT) as f64);
    let (bottom, top) = ((H - BOTTOM) as f64, TOP as f64);
    let x = |v: f64| left + (v - x_lo) / (x_hi - x_lo) * (right - left);
    let y = |v: f64| bottom - (v - lo) / (hi - lo) * (bottom - top);

    // y grid and tick values (right-aligned left of the axis).
    let y_ticks: Vec<(f64, String)> = if log_y {
        (lo.round() as i64..=hi.round() as i64)
            .map(|e| {
                let decimals = (-e).max(0) as usize;
                (e as f64, tick_label(10f64.powi(e as i32), decimals))
            })
            .collect()
    } else {
        let (ticks, decimals) = nice_ticks(lo, hi, 6);
        ticks
            .into_iter()
            .map(|v| (v, tick_label(v, decimals)))
            .collect()
    };
    if log_y {
        // Lighter lines at 2× and 5× each power of ten.
        for e in lo.round() as i64..hi.round() as i64 {
            for m in [2f64, 5.0] {
                let yy = y(e as f64 + m.log10());
                canvas.line((left, yy), (right, yy), MINOR_GRID);
            }
        }
    }
    for (v, label) in &y_ticks {
        let yy = y(*v);
        canvas.line((left, yy), (right, yy), GRID);
        canvas.line((left - 5.0, yy), (left, yy), INK);
        let at = (
            LEFT as i64 - 10 - text_w(label),
            yy.round() as i64 - TEXT_H / 2,
        );
        canvas.text(label, at, false);
    }
    // x tick values (centred below the axis).
    let (x_ticks, x_decimals) = nice_ticks(x_lo, x_hi, 8);
    for v in x_ticks {
        let xx = x(v);
        canvas.line((xx, bottom), (xx, bottom + 5.0), INK);
        let label = tick_label(v, x_decimals);
        let at = (xx.round() as i64 - text_w(&label) / 2, bottom as i64 + 10);
        canvas.text(&label, at, false);
    }
    canvas.line((left, bottom), (right, bottom), INK);
    canvas.line((left, bottom), (left, top), INK);

    // Axis labels, title, legend.
    let x_label_at = (
        (left + right) as i64 / 2 - text_w(chart.x_label) / 2,
        H as i64 - 8 - TEXT_H,
    );
    canvas.text(chart.x_label, x_label_at, false);
    let y_label_at = (10, (top + bottom) as i64 / 2 + text_w(chart.y_label) / 2);
    canvas.text(chart.y_label, y_label_at, true);
    canvas.text(chart.title, (LEFT as i64, 10), false);
    let mut legend_x = LEFT as i64;
    for s in series {
        canvas.square((legend_x + 6, 36 + TEXT_H / 2), 5, s.colour);
        canvas.text(&s.name, (legend_x + 18, 36), false);
        legend_x += 18 + text_w(&s.name) + 28;
    }

    for s in series {
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .filter(usable)
            .map(|&(a, b)| (x(a), y(fy(b))))
            .collect();
        for pair in pts.windows(2) {
            canvas.line(pair[0], pair[1], s.colour);
        }
        if s.markers {
            for &(cx, cy) in &pts {
                canvas.square((cx.round() as i64, cy.round() as i64), 3, s.colour);
            }
        }
    }
    png::encode_rgb(W, H, &canvas.pixels)
}

/// The learning curve: training total loss (grey: every step; blue: moving average over 25
/// steps) and validation total loss (orange, markers), log-scale y.
pub fn learning_curve_png(train: &[(usize, f64)], validation: &[(usize, f64)]) -> Vec<u8> {
    let window = 25usize;
    let smooth: Vec<(f64, f64)> = (0..train.len())
        .map(|i| {
            let slice = &train[i.saturating_sub(window - 1)..=i];
            let mean = slice.iter().map(|p| p.1).sum::<f64>() / slice.len() as f64;
            (train[i].0 as f64, mean)
        })
        .collect();
    let as_f = |v: &[(usize, f64)]| v.iter().map(|&(s, l)| (s as f64, l)).collect();
    line_chart_png(
        &Chart {
            title: "Learning curve",
            x_label: "step",
            y_label: "total loss (log)",
            log_y: true,
        },
        &[
            Series {
                name: "each step".into(),
                points: as_f(train),
                colour: GREY,
                markers: false,
            },
            Series {
                name: format!("mean of {window}"),
                points: smooth,
                colour: BLUE,
                markers: false,
            },
            Series {
                name: "validation".into(),
                points: as_f(validation),
                colour: ORANGE,
                markers: true,
            },
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        let (t, d) = nice_ticks(0.0, 1.0, 5);
        assert_eq!(d, 1);
        assert_eq!(t.len(), 6);
        assert!((t[5] - 1.0).abs() < 1e-12 && t[0] == 0.0);
        let (t, d) = nice_ticks(0.0013, 0.0087, 6);
        assert_eq!(d, 3);
        let labels: Vec<String> = t.iter().map(|&v| tick_label(v, d)).collect();
        assert_eq!(labels, ["0.002", "0.004", "0.006", "0.008"]);
        let (t, d) = nice_ticks(0.0, 2400.0, 8);
        // raw step 300 → 500: 0, 500, …, 2000.
        assert_eq!((d, t.len()), (0, 5));
        assert_eq!(tick_label(t[4], d), "2000");
        assert_eq!(tick_label(1e-4, 0), "1E-4");
        assert_eq!(tick_label(2.5e-5, 6), "2.5E-5");
        assert_eq!(tick_label(-0.5, 1), "-0.5");
        assert_eq!(tick_label(0.01, 2), "0.01");
    }

    /// Decodes the chart and looks where the layout puts things: the legend's swatches in
    /// their series' colours, ink in the title, tick and label areas, each series' colour in
    /// the plot area.
    #[test]
    fn chart_has_title_legend_ticks_and_its_series() {
        let series = |name: &str, colour, k: f64| Series {
            name: name.into(),
            points: (0..10)
                .map(|i| (i as f64 * 10.0, 0.01 * (1.0 + k * i as f64)))
                .collect(),
            colour,
            markers: true,
        };
        let chart = Chart {
            title: "Chamfer vs cases",
            x_label: "training cases",
            y_label: "CD",
            log_y: false,
        };
        let (w, h, px) = png::decode_rgb(&line_chart_png(
            &chart,
            &[series("printmesh", BLUE, 1.0), series("voxel", ORANGE, 0.5)],
        ));
        assert_eq!((w, h), (W, H));
        let count = |x0: usize, x1: usize, y0: usize, y1: usize, c: [u8; 3]| {
            (y0..y1)
                .flat_map(|y| (x0..x1).map(move |x| (x, y)))
                .filter(|&(x, y)| px[y * W + x] == c)
                .count()
        };
        assert!(count(LEFT, W, 0, 30, INK) > 100, "title");
        assert!(
            count(LEFT, LEFT + 14, 30, 52, BLUE) >= 100,
            "first legend swatch"
        );
        let second = LEFT + 18 + text_w("printmesh") as usize + 28;
        assert!(
            count(second, second + 14, 30, 52, ORANGE) >= 100,
            "second legend swatch"
        );
        assert!(
            count(0, LEFT - 8, TOP, H - BOTTOM, INK) > 200,
            "y ticks and label"
        );
        assert!(
            count(LEFT, W, H - BOTTOM + 8, H, INK) > 200,
            "x ticks and label"
        );
        for c in [BLUE, ORANGE] {
            assert!(
                count(LEFT + 1, W - RIGHT, TOP, H - BOTTOM, c) > 100,
                "series {c:?}"
            );
        }
    }

    #[test]
    fn degenerate_data_still_gives_a_chart() {
        let one = Series {
            name: "one".into(),
            points: vec![(5.0, f64::NAN), (5.0, 2.0)],
            colour: BLUE,
            markers: true,
        };
        for log_y in [false, true] {
            let chart = Chart {
                title: "t",
                x_label: "x",
                y_label: "y",
                log_y,
            };
            let (w, h, _) = png::decode_rgb(&line_chart_png(&chart, std::slice::from_ref(&one)));
            assert_eq!((w, h), (W, H));
            let (w, _, _) = png::decode_rgb(&line_chart_png(&chart, &[]));
            assert_eq!(w, W);
        }
    }
}
