//! The display list rasterized into an RGB buffer (anti-aliased lines by distance-to-segment
//! coverage, text from the 8x8 bitmap font of `font8x8`) and encoded as PNG.

use dyad_kit::Error;

use super::{Anchor, Item, Plot};

impl Plot {
    /// The plot rasterized and encoded as PNG (8-bit RGB).
    pub fn png(&self) -> Result<Vec<u8>, Error> {
        let mut c = Canvas::new(self.width as usize, self.height as usize);
        for it in &self.items {
            match it {
                Item::Rect {
                    x,
                    y,
                    w,
                    h,
                    fill,
                    alpha,
                } => c.fill_rect(*x, *y, *w, *h, *fill, *alpha),
                Item::Line {
                    points,
                    width,
                    color,
                    dashed,
                } => c.polyline(points, *width, *color, *dashed),
                Item::Text {
                    x,
                    y,
                    text,
                    scale,
                    anchor,
                    vertical,
                    color,
                } => c.text(*x, *y, text, *scale as usize, *anchor, *vertical, *color),
            }
        }
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width, self.height);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut wr = enc.write_header().map_err(Error::internal)?;
            wr.write_image_data(&c.rgb).map_err(Error::internal)?;
            wr.finish().map_err(Error::internal)?;
        }
        Ok(out)
    }
}

/// An RGB raster with alpha blending.
struct Canvas {
    w: usize,
    h: usize,
    rgb: Vec<u8>,
}

impl Canvas {
    fn new(w: usize, h: usize) -> Canvas {
        Canvas {
            w,
            h,
            rgb: vec![255; w * h * 3],
        }
    }

    fn blend(&mut self, x: usize, y: usize, c: [u8; 3], alpha: f64) {
        if x >= self.w || y >= self.h || alpha <= 0.0 {
            return;
        }
        let a = alpha.min(1.0);
        let i = (y * self.w + x) * 3;
        for (px, ck) in self.rgb[i..i + 3].iter_mut().zip(c) {
            let old = *px as f64;
            *px = (old + (ck as f64 - old) * a).round() as u8;
        }
    }

    fn fill_rect(&mut self, x: f64, y: f64, w: f64, h: f64, c: [u8; 3], alpha: f64) {
        let (xa, xb) = (x.max(0.0), (x + w).min(self.w as f64));
        let (ya, yb) = (y.max(0.0), (y + h).min(self.h as f64));
        if xb <= xa || yb <= ya {
            return;
        }
        for py in ya.floor() as usize..yb.ceil() as usize {
            // Partial coverage of edge pixels keeps edges smooth.
            let cy = (yb.min(py as f64 + 1.0) - ya.max(py as f64)).clamp(0.0, 1.0);
            for px in xa.floor() as usize..xb.ceil() as usize {
                let cx = (xb.min(px as f64 + 1.0) - xa.max(px as f64)).clamp(0.0, 1.0);
                self.blend(px, py, c, alpha * cx * cy);
            }
        }
    }

    /// Draws a polyline with anti-aliased edges: each pixel's coverage is the largest over the
    /// segments (so joints are not darkened twice), then blended once.
    fn polyline(&mut self, points: &[(f64, f64)], width: f64, c: [u8; 3], dashed: bool) {
        if points.len() < 2 {
            return;
        }
        let mut segs: Vec<((f64, f64), (f64, f64))> = Vec::new();
        for p in points.windows(2) {
            let (a, b) = (p[0], p[1]);
            if dashed {
                let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
                let (on, off) = (6.0, 4.0);
                let mut t = 0.0;
                while t < len {
                    let e = (t + on).min(len);
                    let lerp = |s: f64| (a.0 + (b.0 - a.0) * s / len, a.1 + (b.1 - a.1) * s / len);
                    segs.push((lerp(t), lerp(e)));
                    t += on + off;
                }
            } else {
                segs.push((a, b));
            }
        }
        let hw = width / 2.0;
        let (mut xa, mut xb, mut ya, mut yb) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for (a, b) in &segs {
            xa = xa.min(a.0.min(b.0));
            xb = xb.max(a.0.max(b.0));
            ya = ya.min(a.1.min(b.1));
            yb = yb.max(a.1.max(b.1));
        }
        let pad = hw + 1.0;
        let bx0 = (xa - pad).floor().max(0.0) as usize;
        let by0 = (ya - pad).floor().max(0.0) as usize;
        let bx1 = ((xb + pad).ceil().max(0.0) as usize).min(self.w);
        let by1 = ((yb + pad).ceil().max(0.0) as usize).min(self.h);
        if bx1 <= bx0 || by1 <= by0 {
            return;
        }
        let bw = bx1 - bx0;
        let mut cov = vec![0.0f32; bw * (by1 - by0)];
        for (a, b) in &segs {
            let sx0 = ((a.0.min(b.0) - pad).floor().max(bx0 as f64)) as usize;
            let sx1 = ((a.0.max(b.0) + pad).ceil() as usize).min(bx1);
            let sy0 = ((a.1.min(b.1) - pad).floor().max(by0 as f64)) as usize;
            let sy1 = ((a.1.max(b.1) + pad).ceil() as usize).min(by1);
            let (dx, dy) = (b.0 - a.0, b.1 - a.1);
            let l2 = dx * dx + dy * dy;
            for py in sy0..sy1 {
                for px in sx0..sx1 {
                    let (qx, qy) = (px as f64 + 0.5, py as f64 + 0.5);
                    let t = if l2 > 0.0 {
                        (((qx - a.0) * dx + (qy - a.1) * dy) / l2).clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    let (ex, ey) = (a.0 + t * dx - qx, a.1 + t * dy - qy);
                    let d = (ex * ex + ey * ey).sqrt();
                    let v = (hw + 0.5 - d).clamp(0.0, 1.0) as f32;
                    let cell = &mut cov[(py - by0) * bw + (px - bx0)];
                    if v > *cell {
                        *cell = v;
                    }
                }
            }
        }
        for py in by0..by1 {
            for px in bx0..bx1 {
                let v = cov[(py - by0) * bw + (px - bx0)];
                if v > 0.0 {
                    self.blend(px, py, c, v as f64);
                }
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn text(
        &mut self,
        x: f64,
        y: f64,
        text: &str,
        scale: usize,
        anchor: Anchor,
        vertical: bool,
        c: [u8; 3],
    ) {
        let s = scale.max(1);
        let len = text.chars().count() * 8 * s;
        let offset = match anchor {
            Anchor::Start => 0.0,
            Anchor::Middle => len as f64 / 2.0,
            Anchor::End => len as f64,
        };
        let half = 4.0 * s as f64;
        for (ci, ch) in text.chars().enumerate() {
            let code = ch as usize;
            let glyph = if code < 128 {
                font8x8::legacy::BASIC_LEGACY[code]
            } else {
                font8x8::legacy::BASIC_LEGACY[b'?' as usize]
            };
            for (gy, bits) in glyph.iter().enumerate() {
                for gx in 0..8 {
                    if bits & (1 << gx) == 0 {
                        continue;
                    }
                    // Position along and across the text line, in pixels from its anchor.
                    let along = (ci * 8 + gx) as f64 * s as f64 - offset;
                    let across = gy as f64 * s as f64 - half;
                    for dy in 0..s {
                        for dx in 0..s {
                            let (px, py) = if vertical {
                                (x + across + dy as f64, y - along - dx as f64)
                            } else {
                                (x + along + dx as f64, y + across + dy as f64)
                            };
                            if px >= 0.0 && py >= 0.0 {
                                self.blend(px as usize, py as usize, c, 1.0);
                            }
                        }
                    }
                }
            }
        }
    }
}
