//! A 5 × 7 pixel bitmap font for the charts' titles, axis labels, tick values and legends:
//! upper-case letters, digits and the punctuation numbers and units need. Drawn here, glyph by
//! glyph, because a font-rendering crate would bring a TrueType parser and a font file into a
//! tool that needs forty glyphs. Text is drawn upper-case; a character without a glyph is
//! drawn as `?`.

/// Glyph width in font pixels; characters advance by `GLYPH_W + 1`.
pub const GLYPH_W: usize = 5;
/// Glyph height in font pixels.
pub const GLYPH_H: usize = 7;

/// Rows top to bottom; `#` is ink.
const GLYPHS: &[(char, [&str; GLYPH_H])] = &[
    (
        '0',
        [
            ".###.", "#...#", "#..##", "#.#.#", "##..#", "#...#", ".###.",
        ],
    ),
    (
        '1',
        [
            "..#..", ".##..", "..#..", "..#..", "..#..", "..#..", ".###.",
        ],
    ),
    (
        '2',
        [
            ".###.", "#...#", "....#", "...#.", "..#..", ".#...", "#####",
        ],
    ),
    (
        '3',
        [
            "#####", "...#.", "..#..", "...#.", "....#", "#...#", ".###.",
        ],
    ),
    (
        '4',
        [
            "...#.", "..##.", ".#.#.", "#..#.", "#####", "...#.", "...#.",
        ],
    ),
    (
        '5',
        [
            "#####", "#....", "####.", "....#", "....#", "#...#", ".###.",
        ],
    ),
    (
        '6',
        [
            "..##.", ".#...", "#....", "####.", "#...#", "#...#", ".###.",
        ],
    ),
    (
        '7',
        [
            "#####", "....#", "...#.", "..#..", ".#...", ".#...", ".#...",
        ],
    ),
    (
        '8',
        [
            ".###.", "#...#", "#...#", ".###.", "#...#", "#...#", ".###.",
        ],
    ),
    (
        '9',
        [
            ".###.", "#...#", "#...#", ".####", "....#", "...#.", ".##..",
        ],
    ),
    (
        'A',
        [
            ".###.", "#...#", "#...#", "#####", "#...#", "#...#", "#...#",
        ],
    ),
    (
        'B',
        [
            "####.", "#...#", "#...#", "####.", "#...#", "#...#", "####.",
        ],
    ),
    (
        'C',
        [
            ".###.", "#...#", "#....", "#....", "#....", "#...#", ".###.",
        ],
    ),
    (
        'D',
        [
            "####.", "#...#", "#...#", "#...#", "#...#", "#...#", "####.",
        ],
    ),
    (
        'E',
        [
            "#####", "#....", "#....", "####.", "#....", "#....", "#####",
        ],
    ),
    (
        'F',
        [
            "#####", "#....", "#....", "####.", "#....", "#....", "#....",
        ],
    ),
    (
        'G',
        [
            ".###.", "#...#", "#....", "#.###", "#...#", "#...#", ".####",
        ],
    ),
    (
        'H',
        [
            "#...#", "#...#", "#...#", "#####", "#...#", "#...#", "#...#",
        ],
    ),
    (
        'I',
        [
            ".###.", "..#..", "..#..", "..#..", "..#..", "..#..", ".###.",
        ],
    ),
    (
        'J',
        [
            "..###", "...#.", "...#.", "...#.", "...#.", "#..#.", ".##..",
        ],
    ),
    (
        'K',
        [
            "#...#", "#..#.", "#.#..", "##...", "#.#..", "#..#.", "#...#",
        ],
    ),
    (
        'L',
        [
            "#....", "#....", "#....", "#....", "#....", "#....", "#####",
        ],
    ),
    (
        'M',
        [
            "#...#", "##.##", "#.#.#", "#.#.#", "#...#", "#...#", "#...#",
        ],
    ),
    (
        'N',
        [
            "#...#", "#...#", "##..#", "#.#.#", "#..##", "#...#", "#...#",
        ],
    ),
    (
        'O',
        [
            ".###.", "#...#", "#...#", "#...#", "#...#", "#...#", ".###.",
        ],
    ),
    (
        'P',
        [
            "####.", "#...#", "#...#", "####.", "#....", "#....", "#....",
        ],
    ),
    (
        'Q',
        [
            ".###.", "#...#", "#...#", "#...#", "#.#.#", "#..#.", ".##.#",
        ],
    ),
    (
        'R',
        [
            "####.", "#...#", "#...#", "####.", "#.#..", "#..#.", "#...#",
        ],
    ),
    (
        'S',
        [
            ".####", "#....", "#....", ".###.", "....#", "....#", "####.",
        ],
    ),
    (
        'T',
        [
            "#####", "..#..", "..#..", "..#..", "..#..", "..#..", "..#..",
        ],
    ),
    (
        'U',
        [
            "#...#", "#...#", "#...#", "#...#", "#...#", "#...#", ".###.",
        ],
    ),
    (
        'V',
        [
            "#...#", "#...#", "#...#", "#...#", "#...#", ".#.#.", "..#..",
        ],
    ),
    (
        'W',
        [
            "#...#", "#...#", "#...#", "#.#.#", "#.#.#", "#.#.#", ".#.#.",
        ],
    ),
    (
        'X',
        [
            "#...#", "#...#", ".#.#.", "..#..", ".#.#.", "#...#", "#...#",
        ],
    ),
    (
        'Y',
        [
            "#...#", "#...#", ".#.#.", "..#..", "..#..", "..#..", "..#..",
        ],
    ),
    (
        'Z',
        [
            "#####", "....#", "...#.", "..#..", ".#...", "#....", "#####",
        ],
    ),
    (
        ' ',
        [
            ".....", ".....", ".....", ".....", ".....", ".....", ".....",
        ],
    ),
    (
        '.',
        [
            ".....", ".....", ".....", ".....", ".....", ".##..", ".##..",
        ],
    ),
    (
        ',',
        [
            ".....", ".....", ".....", ".....", ".##..", "..#..", ".#...",
        ],
    ),
    (
        '-',
        [
            ".....", ".....", ".....", ".###.", ".....", ".....", ".....",
        ],
    ),
    (
        '+',
        [
            ".....", "..#..", "..#..", "#####", "..#..", "..#..", ".....",
        ],
    ),
    (
        '%',
        [
            "##..#", "##..#", "...#.", "..#..", ".#...", "#..##", "#..##",
        ],
    ),
    (
        '(',
        [
            "...#.", "..#..", ".#...", ".#...", ".#...", "..#..", "...#.",
        ],
    ),
    (
        ')',
        [
            ".#...", "..#..", "...#.", "...#.", "...#.", "..#..", ".#...",
        ],
    ),
    (
        '/',
        [
            "....#", "....#", "...#.", "..#..", ".#...", "#....", "#....",
        ],
    ),
    (
        ':',
        [
            ".....", ".##..", ".##..", ".....", ".##..", ".##..", ".....",
        ],
    ),
    (
        '=',
        [
            ".....", ".....", "#####", ".....", "#####", ".....", ".....",
        ],
    ),
    (
        '_',
        [
            ".....", ".....", ".....", ".....", ".....", ".....", "#####",
        ],
    ),
    (
        '*',
        [
            ".....", "#...#", ".#.#.", "..#..", ".#.#.", "#...#", ".....",
        ],
    ),
    (
        '?',
        [
            ".###.", "#...#", "....#", "...#.", "..#..", ".....", "..#..",
        ],
    ),
];

fn glyph(c: char) -> &'static [&'static str; GLYPH_H] {
    let c = c.to_ascii_uppercase();
    let c = if c == '×' { '*' } else { c };
    GLYPHS
        .iter()
        .find(|(g, _)| *g == c)
        .or_else(|| GLYPHS.iter().find(|(g, _)| *g == '?'))
        .map(|(_, rows)| rows)
        .expect("the font has '?'")
}

/// Width in image pixels of `text` drawn at `scale`.
pub fn text_width(text: &str, scale: usize) -> usize {
    let n = text.chars().count();
    (n * (GLYPH_W + 1)).saturating_sub(1) * scale
}

/// Calls `ink(x, y)` for every image pixel of `text` with its top-left corner at (x, y),
/// `scale` image pixels per font pixel; `vertical` turns it 90° anticlockwise (reading bottom
/// to top, the corner is then the bottom-left).
pub fn draw_text(
    text: &str,
    (x, y): (i64, i64),
    scale: usize,
    vertical: bool,
    mut ink: impl FnMut(i64, i64),
) {
    let s = scale as i64;
    for (i, c) in text.chars().enumerate() {
        let advance = (i * (GLYPH_W + 1)) as i64 * s;
        for (row, bits) in glyph(c).iter().enumerate() {
            for (col, bit) in bits.bytes().enumerate() {
                if bit != b'#' {
                    continue;
                }
                let (u, v) = (advance + col as i64 * s, row as i64 * s);
                for dy in 0..s {
                    for dx in 0..s {
                        let (gx, gy) = (u + dx, v + dy);
                        if vertical {
                            ink(x + gy, y - gx);
                        } else {
                            ink(x + gx, y + gy);
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_glyph_is_five_by_seven_and_unique() {
        for (i, (c, rows)) in GLYPHS.iter().enumerate() {
            assert!(
                rows.iter()
                    .all(|r| r.len() == GLYPH_W && r.bytes().all(|b| b == b'#' || b == b'.')),
                "{c}"
            );
            assert!(GLYPHS[..i].iter().all(|(d, _)| d != c), "{c} twice");
            if *c != ' ' {
                assert!(rows.iter().any(|r| r.contains('#')), "{c} has no ink");
            }
        }
        // What the charts print: digits, exponents, percentages, words.
        for c in "0123456789E-+.%ABCDEFGHIJKLMNOPQRSTUVWXYZ()/:,".chars() {
            assert!(GLYPHS.iter().any(|(g, _)| *g == c), "{c} missing");
        }
    }

    #[test]
    fn text_is_drawn_where_and_as_large_as_asked() {
        // "1-" at scale 2: ink pixels = 4 × the glyphs' '#' count, inside the text's box.
        let hashes: usize = "1-"
            .chars()
            .map(|c| {
                glyph(c)
                    .iter()
                    .map(|r| r.matches('#').count())
                    .sum::<usize>()
            })
            .sum();
        let mut pixels = Vec::new();
        draw_text("1-", (10, 20), 2, false, |x, y| pixels.push((x, y)));
        assert_eq!(pixels.len(), 4 * hashes);
        let w = text_width("1-", 2) as i64;
        assert_eq!(w, 22);
        assert!(
            pixels
                .iter()
                .all(|&(x, y)| (10..10 + w).contains(&x) && (20..34).contains(&y))
        );
        // Vertical text occupies the transposed box, above its corner.
        let mut up = Vec::new();
        draw_text("1-", (10, 100), 2, true, |x, y| up.push((x, y)));
        assert_eq!(up.len(), pixels.len());
        assert!(
            up.iter()
                .all(|&(x, y)| (10..24).contains(&x) && (100 - w + 1..=100).contains(&y))
        );
        // Lower case is drawn as upper case; unknown characters as '?'.
        let draw = |t: &str| {
            let mut v = Vec::new();
            draw_text(t, (0, 0), 1, false, |x, y| v.push((x, y)));
            v
        };
        assert_eq!(draw("loss"), draw("LOSS"));
        assert_eq!(draw("é"), draw("?"));
    }
}
