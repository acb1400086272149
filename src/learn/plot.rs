//! A tiny line plotter for training curves, written as PNG with the `png` crate: panels with
//! axes, ticks, numbers, a title and a legend (a built-in 5×7 pixel font).

use std::path::Path;

use crate::{Error, Result};

/// One line of a panel.
#[derive(Clone, Debug)]
pub struct Series {
    /// Legend text.
    pub name: String,
    /// RGB colour.
    pub color: [u8; 3],
    /// (x, y) points, drawn in order.
    pub points: Vec<(f64, f64)>,
}

/// One chart.
#[derive(Clone, Debug)]
pub struct Panel {
    /// Title above the chart.
    pub title: String,
    /// Label under the x axis.
    pub x_label: String,
    /// The lines.
    pub series: Vec<Series>,
    /// Fixed y range, or `None` to fit the data.
    pub y_range: Option<(f64, f64)>,
    /// Ticks on whole x values only (epochs).
    pub integer_x: bool,
    /// Legend in the lower right corner instead of the upper right.
    pub legend_bottom: bool,
}

/// An RGB image being drawn.
struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

impl Canvas {
    fn new(w: usize, h: usize) -> Self {
        Canvas {
            w,
            h,
            px: vec![255; w * h * 3],
        }
    }

    fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let i = (y as usize * self.w + x as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }

    fn rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
        for y in y0..=y1 {
            for x in x0..=x1 {
                self.set(x, y, c);
            }
        }
    }

    /// A line `t` pixels thick.
    fn line(&mut self, a: (f64, f64), b: (f64, f64), t: i64, c: [u8; 3]) {
        let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
        for i in 0..=steps {
            let f = i as f64 / steps as f64;
            let x = (a.0 + (b.0 - a.0) * f).round() as i64;
            let y = (a.1 + (b.1 - a.1) * f).round() as i64;
            self.rect(x - t / 2, y - t / 2, x + (t - 1) / 2, y + (t - 1) / 2, c);
        }
    }

    /// Text at (x, y) (top-left), glyphs scaled by `s`.
    fn text(&mut self, x: i64, y: i64, s: i64, text: &str, c: [u8; 3]) {
        for (k, ch) in text.chars().enumerate() {
            let g = glyph(ch);
            let gx = x + k as i64 * 6 * s;
            for (row, bits) in g.iter().enumerate() {
                for col in 0..5 {
                    if bits & (0x10 >> col) != 0 {
                        let px = gx + col * s;
                        let py = y + row as i64 * s;
                        self.rect(px, py, px + s - 1, py + s - 1, c);
                    }
                }
            }
        }
    }

    fn text_width(s: i64, text: &str) -> i64 {
        text.chars().count() as i64 * 6 * s - s
    }

    fn png(&self) -> Result<Vec<u8>> {
        let mut out = Vec::new();
        let mut enc = png::Encoder::new(&mut out, self.w as u32, self.h as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let err = |e: png::EncodingError| Error::invalid("png", e.to_string());
        let mut wr = enc.write_header().map_err(err)?;
        wr.write_image_data(&self.px).map_err(err)?;
        wr.finish().map_err(err)?;
        Ok(out)
    }
}

/// Round tick positions covering `[lo, hi]`, about `n` of them.
fn ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / n.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let (k0, k1) = (
        (lo / step - 1e-9).ceil() as i64,
        (hi / step + 1e-9).floor() as i64,
    );
    (k0..=k1).map(|k| k as f64 * step).collect()
}

fn fmt_tick(v: f64, step: f64) -> String {
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10()).ceil() as usize
    };
    format!("{v:.decimals$}")
}

/// Draws the panels side by side (each `panel_w × h` pixels) and writes a PNG atomically.
pub fn write_png(path: &Path, panels: &[Panel], panel_w: usize, h: usize) -> Result<()> {
    let mut cv = Canvas::new(panel_w * panels.len().max(1), h);
    for (k, p) in panels.iter().enumerate() {
        draw_panel(&mut cv, p, (k * panel_w) as i64, panel_w as i64, h as i64);
    }
    crate::error::write_atomic(path, &cv.png()?)
}

fn draw_panel(cv: &mut Canvas, p: &Panel, ox: i64, w: i64, h: i64) {
    let (left, right, top, bottom) = (ox + 70, ox + w - 20, 40i64, h - 50);
    let black = [0, 0, 0];
    let grey = [225, 225, 225];
    let pts = p.series.iter().flat_map(|s| s.points.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in pts.filter(|(x, y)| x.is_finite() && y.is_finite()) {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if let Some((a, b)) = p.y_range {
        (y0, y1) = (a, b);
    }
    if x1 - x0 < 1e-9 {
        x1 = x0 + 1.0;
    }
    if y1 - y0 < 1e-9 {
        (y0, y1) = (y0 - 0.5, y1 + 0.5);
    } else if p.y_range.is_none() {
        let pad = (y1 - y0) * 0.05;
        (y0, y1) = (y0 - pad, y1 + pad);
    }
    let sx = |x: f64| left as f64 + (x - x0) / (x1 - x0) * (right - left) as f64;
    let sy = |y: f64| bottom as f64 - (y - y0) / (y1 - y0) * (bottom - top) as f64;
    // Grid, ticks and numbers.
    let yt = ticks(y0, y1, 5);
    let ystep = if yt.len() > 1 { yt[1] - yt[0] } else { 1.0 };
    for &t in &yt {
        let y = sy(t).round() as i64;
        cv.rect(left, y, right, y, grey);
        cv.rect(left - 5, y, left, y, black);
        let s = fmt_tick(t, ystep);
        cv.text(left - 8 - Canvas::text_width(1, &s), y - 3, 1, &s, black);
    }
    let xt: Vec<f64> = match p.integer_x {
        true if x1 - x0 < 6.0 => (x0.ceil() as i64..=x1.floor() as i64)
            .map(|v| v as f64)
            .collect(),
        true => ticks(x0, x1, 6)
            .into_iter()
            .filter(|t| t.fract() == 0.0)
            .collect(),
        false => ticks(x0, x1, 6),
    };
    let xstep = if xt.len() > 1 { xt[1] - xt[0] } else { 1.0 };
    for &t in &xt {
        let x = sx(t).round() as i64;
        cv.rect(x, top, x, bottom, grey);
        cv.rect(x, bottom, x, bottom + 5, black);
        let s = fmt_tick(t, xstep);
        cv.text(x - Canvas::text_width(1, &s) / 2, bottom + 9, 1, &s, black);
    }
    cv.rect(left, top, left, bottom, black);
    cv.rect(left, bottom, right, bottom, black);
    let tw = Canvas::text_width(2, &p.title);
    cv.text(ox + w / 2 - tw / 2, 12, 2, &p.title, black);
    let lw = Canvas::text_width(1, &p.x_label);
    cv.text(
        (left + right) / 2 - lw / 2,
        bottom + 26,
        1,
        &p.x_label,
        black,
    );
    // Lines, markers and legend.
    for (k, s) in p.series.iter().enumerate() {
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .map(|&(x, y)| (sx(x), sy(y.clamp(y0, y1))))
            .collect();
        for w in pts.windows(2) {
            cv.line(w[0], w[1], 2, s.color);
        }
        for &(x, y) in &pts {
            let (x, y) = (x.round() as i64, y.round() as i64);
            cv.rect(x - 2, y - 2, x + 2, y + 2, s.color);
        }
        let ly = match p.legend_bottom {
            false => top + 8 + k as i64 * 14,
            true => bottom - 10 - (p.series.len() - k) as i64 * 14,
        };
        let lx = right - 10 - Canvas::text_width(1, &s.name) - 24;
        cv.rect(lx, ly + 2, lx + 16, ly + 4, s.color);
        cv.text(lx + 22, ly, 1, &s.name, black);
    }
}

/// 5×7 glyphs, one byte per row (bit 4 = leftmost column); lower case draws as upper case.
fn glyph(c: char) -> [u8; 7] {
    match c.to_ascii_uppercase() {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        ',' => [0, 0, 0, 0, 0x0C, 0x04, 0x08],
        '-' => [0, 0, 0, 0x1F, 0, 0, 0],
        '+' => [0, 0x04, 0x04, 0x1F, 0x04, 0x04, 0],
        ':' => [0, 0x0C, 0x0C, 0, 0x0C, 0x0C, 0],
        '/' => [0, 0x01, 0x02, 0x04, 0x08, 0x10, 0],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '=' => [0, 0, 0x1F, 0, 0x1F, 0, 0],
        '_' => [0, 0, 0, 0, 0, 0, 0x1F],
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        _ => [0; 7],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round() {
        let t = ticks(0.0, 1.0, 5);
        assert_eq!(t.len(), 6);
        assert!(t
            .iter()
            .zip([0.0, 0.2, 0.4, 0.6, 0.8, 1.0])
            .all(|(a, b)| (a - b).abs() < 1e-9));
        assert_eq!(ticks(1.0, 20.0, 6), vec![5.0, 10.0, 15.0, 20.0]);
    }
}
