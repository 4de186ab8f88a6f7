//! Line charts as PNG: the training learning curve and the evaluation's plots. No text is
//! drawn (no font): the numbers are in the CSV files written next to every chart, and the
//! chart's caption in the markdown says what the colours are. Linear or log-scale y, grid
//! lines at round values.
//!
//! The PNG encoder is written here (≈40 lines: signature, IHDR/IDAT/IEND chunks, CRC-32, zlib
//! through flate2) because adding the `png` crate changes `miniz_oxide`'s features, which
//! rebuilds the whole burn stack for every contributor.

use flate2::Compression;
use flate2::write::ZlibEncoder;
use std::io::Write;

const W: usize = 800;
const H: usize = 480;
const MARGIN: usize = 40;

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

    fn png(&self) -> Vec<u8> {
        let mut raw = Vec::with_capacity(H * (1 + 3 * W));
        for row in self.pixels.chunks(W) {
            raw.push(0); // filter: none
            raw.extend(row.iter().flatten());
        }
        let mut z = ZlibEncoder::new(Vec::new(), Compression::default());
        z.write_all(&raw).expect("writing to memory");
        let idat = z.finish().expect("writing to memory");
        let mut ihdr = Vec::with_capacity(13);
        ihdr.extend((W as u32).to_be_bytes());
        ihdr.extend((H as u32).to_be_bytes());
        ihdr.extend([8, 2, 0, 0, 0]); // 8-bit RGB, deflate, no filter method, no interlace
        let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
        for (kind, data) in [(b"IHDR", &ihdr), (b"IDAT", &idat), (b"IEND", &Vec::new())] {
            out.extend((data.len() as u32).to_be_bytes());
            let start = out.len();
            out.extend(kind);
            out.extend(data);
            let crc = crc32(&out[start..]);
            out.extend(crc.to_be_bytes());
        }
        out
    }
}

/// CRC-32 (IEEE, reflected), bitwise: PNG chunks are few and small.
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 == 1 {
                (c >> 1) ^ 0xEDB8_8320
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// One line of a chart: points (x, y), its colour, and whether its points get square markers.
pub struct Series {
    pub points: Vec<(f64, f64)>,
    pub colour: [u8; 3],
    pub markers: bool,
}

/// PNG of `series` on shared axes (x and y ranges cover every finite point; log-scale y skips
/// non-positive values). Horizontal grid lines at each power of ten (log) or ten steps (linear).
pub fn line_chart_png(series: &[Series], log_y: bool) -> Vec<u8> {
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
        let pad = ((hi - lo) * 0.05).max(1e-9);
        (lo, hi) = (lo - pad, hi + pad);
    }
    if x_hi <= x_lo {
        x_hi = x_lo + 1.0;
    }
    let (left, right) = (MARGIN as f64, (W - MARGIN) as f64);
    let (bottom, top) = ((H - MARGIN) as f64, MARGIN as f64);
    let x = |v: f64| left + (v - x_lo) / (x_hi - x_lo) * (right - left);
    let y = |v: f64| bottom - (v - lo) / (hi - lo) * (bottom - top);
    let grid = [225, 225, 225];
    let ticks = if log_y {
        (hi - lo).round() as usize
    } else {
        10
    };
    for i in 0..=ticks {
        let yy = y(lo + (hi - lo) * i as f64 / ticks.max(1) as f64);
        canvas.line((left, yy), (right, yy), grid);
    }
    canvas.line((left, bottom), (right, bottom), [0; 3]);
    canvas.line((left, bottom), (left, top), [0; 3]);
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
                for dy in -3..=3 {
                    for dx in -3..=3 {
                        canvas.dot(cx.round() as i64 + dx, cy.round() as i64 + dy, s.colour);
                    }
                }
            }
        }
    }
    canvas.png()
}

/// Colours of the charts: training/ours blue, validation/baseline orange, raw grey.
pub const BLUE: [u8; 3] = [31, 90, 200];
pub const ORANGE: [u8; 3] = [235, 120, 20];
pub const GREY: [u8; 3] = [200, 200, 200];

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
        &[
            Series {
                points: as_f(train),
                colour: GREY,
                markers: false,
            },
            Series {
                points: smooth,
                colour: BLUE,
                markers: false,
            },
            Series {
                points: as_f(validation),
                colour: ORANGE,
                markers: true,
            },
        ],
        true,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_of_known_input() {
        // The standard check value of CRC-32/ISO-HDLC.
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }
}
