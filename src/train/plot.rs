//! The learning curve as a PNG: training total loss (thin grey: every step; blue: moving
//! average over 25 steps) and validation total loss (orange dots joined), log-scale y with a
//! grid line at every power of ten, x from step 0 to the last step. The numbers themselves are
//! in the CSV logs next to it.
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

/// The PNG of a learning curve: `train` and `validation` are (step, total loss) pairs.
/// Non-finite and non-positive losses are skipped (log scale).
pub fn learning_curve_png(train: &[(usize, f64)], validation: &[(usize, f64)]) -> Vec<u8> {
    let keep = |v: &[(usize, f64)]| -> Vec<(usize, f64)> {
        v.iter()
            .copied()
            .filter(|(_, l)| l.is_finite() && *l > 0.0)
            .collect()
    };
    let (train, validation) = (keep(train), keep(validation));
    let mut canvas = Canvas::new();
    let all = || train.iter().chain(&validation);
    let last_step = all().map(|p| p.0).max().unwrap_or(1).max(1) as f64;
    let lo = all().map(|p| p.1.log10()).fold(f64::INFINITY, f64::min);
    let hi = all().map(|p| p.1.log10()).fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) = if lo.is_finite() {
        (lo.floor(), hi.ceil().max(lo.floor() + 1.0))
    } else {
        (-1.0, 1.0)
    };
    let x = |step: f64| MARGIN as f64 + step / last_step * (W - 2 * MARGIN) as f64;
    let y =
        |loss: f64| (H - MARGIN) as f64 - (loss.log10() - lo) / (hi - lo) * (H - 2 * MARGIN) as f64;
    // Axes and one grid line per decade.
    let grid = [225, 225, 225];
    let mut decade = lo;
    while decade <= hi {
        let yy = y(10f64.powf(decade));
        canvas.line((MARGIN as f64, yy), ((W - MARGIN) as f64, yy), grid);
        decade += 1.0;
    }
    let axis = [0, 0, 0];
    let (x0, y0) = (MARGIN as f64, (H - MARGIN) as f64);
    canvas.line((x0, y0), ((W - MARGIN) as f64, y0), axis);
    canvas.line((x0, y0), (x0, MARGIN as f64), axis);
    for pair in train.windows(2) {
        canvas.line(
            (x(pair[0].0 as f64), y(pair[0].1)),
            (x(pair[1].0 as f64), y(pair[1].1)),
            [200, 200, 200],
        );
    }
    let window = 25usize;
    let smooth: Vec<(f64, f64)> = (0..train.len())
        .map(|i| {
            let from = i.saturating_sub(window - 1);
            let slice = &train[from..=i];
            let mean = slice.iter().map(|p| p.1).sum::<f64>() / slice.len() as f64;
            (train[i].0 as f64, mean)
        })
        .collect();
    for pair in smooth.windows(2) {
        canvas.line(
            (x(pair[0].0), y(pair[0].1)),
            (x(pair[1].0), y(pair[1].1)),
            [31, 90, 200],
        );
    }
    let orange = [235, 120, 20];
    for pair in validation.windows(2) {
        canvas.line(
            (x(pair[0].0 as f64), y(pair[0].1)),
            (x(pair[1].0 as f64), y(pair[1].1)),
            orange,
        );
    }
    for &(s, l) in &validation {
        let (cx, cy) = (x(s as f64).round() as i64, y(l).round() as i64);
        for dy in -3..=3 {
            for dx in -3..=3 {
                canvas.dot(cx + dx, cy + dy, orange);
            }
        }
    }
    canvas.png()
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
