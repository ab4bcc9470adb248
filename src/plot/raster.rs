//! The PNG backend: plotters' bitmap backend, with its text drawn here.
//!
//! plotters 0.3.7 draws text on a bitmap through ab_glyph (`plotters/src/style/font/ab_glyph.rs`)
//! with each glyph placed at `(size / 2 + top of its pixel bounds) as i32` — truncated toward
//! zero, so at an odd size a short glyph lands a pixel above the baseline of a tall one (a tick
//! label "6.0" reads "6·0") — and at its caret without its left bearing, so a combining accent
//! (τ̂) lands after its letter instead of over it. Here each glyph is positioned by ab_glyph
//! itself at its exact, sub-pixel caret and baseline, kerned, and rasterised with its bearings.
//! The text's box is plotters' own estimate (so the chart layout, which measured the text the
//! same way, is unchanged), its top at the font's ascent above the baseline.
//!
//! Everything but text is the bitmap backend's.

use ab_glyph::{point, Font, FontRef, PxScale, ScaleFont};
use plotters::backend::BitMapBackend;
use plotters_backend::text_anchor::{HPos, VPos};
use plotters_backend::{
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingBackend, DrawingErrorKind,
};

/// The error of the wrapped bitmap backend.
type BitmapError = <BitMapBackend<'static> as DrawingBackend>::ErrorType;

/// A bitmap backend whose text is laid out glyph by glyph with one embedded font.
pub(crate) struct PngBackend<'a> {
    inner: BitMapBackend<'a>,
    font: FontRef<'static>,
}

impl<'a> PngBackend<'a> {
    /// Wraps `inner`, drawing every text in `font` (a TrueType file: the family and style a
    /// text asks for are not looked up).
    ///
    /// # Errors
    /// The bytes are not a font.
    pub(crate) fn new(inner: BitMapBackend<'a>, font: &'static [u8]) -> Result<Self, String> {
        let font = FontRef::try_from_slice(font).map_err(|e| format!("embedded font: {e}"))?;
        Ok(Self { inner, font })
    }
}

impl DrawingBackend for PngBackend<'_> {
    type ErrorType = BitmapError;

    fn get_size(&self) -> (u32, u32) {
        self.inner.get_size()
    }

    fn ensure_prepared(&mut self) -> Result<(), DrawingErrorKind<BitmapError>> {
        self.inner.ensure_prepared()
    }

    fn present(&mut self) -> Result<(), DrawingErrorKind<BitmapError>> {
        self.inner.present()
    }

    fn draw_pixel(
        &mut self,
        point: BackendCoord,
        color: BackendColor,
    ) -> Result<(), DrawingErrorKind<BitmapError>> {
        self.inner.draw_pixel(point, color)
    }

    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), DrawingErrorKind<BitmapError>> {
        self.inner.draw_line(from, to, style)
    }

    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<BitmapError>> {
        self.inner.draw_rect(upper_left, bottom_right, style, fill)
    }

    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<BitmapError>> {
        self.inner.draw_path(path, style)
    }

    fn draw_circle<S: BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<BitmapError>> {
        self.inner.draw_circle(center, radius, style, fill)
    }

    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<BitmapError>> {
        self.inner.fill_polygon(vert, style)
    }

    fn blit_bitmap(
        &mut self,
        pos: BackendCoord,
        size: (u32, u32),
        src: &[u8],
    ) -> Result<(), DrawingErrorKind<BitmapError>> {
        self.inner.blit_bitmap(pos, size, src)
    }

    fn draw_text<S: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &S,
        pos: BackendCoord,
    ) -> Result<(), DrawingErrorKind<BitmapError>> {
        let color = style.color();
        if color.alpha == 0.0 {
            return Ok(());
        }
        // the anchor as plotters' default `draw_text` computes it, on plotters' own text box
        let ((min_x, min_y), (max_x, max_y)) = style
            .layout_box(text)
            .map_err(|e| DrawingErrorKind::FontError(Box::new(e)))?;
        let (width, height) = (max_x - min_x, max_y - min_y);
        let dx = match style.anchor().h_pos {
            HPos::Left => 0,
            HPos::Right => -width,
            HPos::Center => -width / 2,
        };
        let dy = match style.anchor().v_pos {
            VPos::Top => 0,
            VPos::Center => -height / 2,
            VPos::Bottom => -height,
        };
        let trans = style.transform();
        let (w, h) = self.inner.get_size();
        let scale = PxScale::from(style.size() as f32);
        let font = self.font.as_scaled(scale);
        let baseline = font.ascent();
        let mut caret = 0.0f32;
        let mut prev = None;
        let mut coverage: Vec<(i32, i32, f32)> = Vec::new();
        for c in text.chars() {
            let id = font.glyph_id(c);
            if let Some(p) = prev {
                caret += font.kern(p, id);
            }
            prev = Some(id);
            let glyph = id.with_scale_and_position(scale, point(caret, baseline));
            caret += font.h_advance(id);
            let Some(outline) = self.font.outline_glyph(glyph) else {
                continue; // a space
            };
            let bounds = outline.px_bounds();
            let (x0, y0) = (bounds.min.x as i32, bounds.min.y as i32);
            outline.draw(|x, y, c| coverage.push((x0 + x as i32, y0 + y as i32, c)));
        }
        for (x, y, c) in coverage {
            let (x, y) = trans.transform(x + dx, y + dy);
            let (x, y) = (pos.0 + x, pos.1 + y);
            if x >= 0 && y >= 0 && (x as u32) < w && (y as u32) < h {
                let alpha = color.alpha * f64::from(c.min(1.0));
                self.inner.draw_pixel(
                    (x, y),
                    BackendColor {
                        alpha,
                        rgb: color.rgb,
                    },
                )?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plotters::prelude::*;

    /// One glyph (or glyphs touching) of a rendered text.
    #[derive(Debug, PartialEq)]
    struct Blob {
        cols: std::ops::RangeInclusive<usize>,
        top: usize,
        bottom: usize,
    }

    /// `text` drawn black on white at `size` px, its top-left at (4, 4): per inked blob, left to
    /// right (split at blank columns), its columns and its highest and lowest rows.
    fn blobs(text: &str, size: u32) -> Vec<Blob> {
        let (w, h) = (160u32, 60u32);
        let mut px = vec![255u8; (w * h * 3) as usize];
        {
            let backend = PngBackend::new(
                BitMapBackend::with_buffer(&mut px, (w, h)),
                super::super::FONT,
            )
            .unwrap();
            let root = backend.into_drawing_area();
            super::super::register_font();
            let style = ("sans-serif", size).into_font().color(&BLACK);
            root.draw(&Text::new(text.to_string(), (4, 4), style))
                .unwrap();
            root.present().unwrap();
        }
        let ink = |x: usize, y: usize| f64::from(255 - px[(y * w as usize + x) * 3]) / 255.0;
        let cols: Vec<bool> = (0..w as usize)
            .map(|x| (0..h as usize).any(|y| ink(x, y) > 0.0))
            .collect();
        let mut out = Vec::new();
        let mut x = 0;
        while x < cols.len() {
            if !cols[x] {
                x += 1;
                continue;
            }
            let start = x;
            while x < cols.len() && cols[x] {
                x += 1;
            }
            // the lowest row inked at least half as much as the blob's most inked one: a
            // narrow glyph (the point) never covers a whole pixel column, so no fixed level
            let row_ink = |y: usize| (start..x).map(|cx| ink(cx, y)).fold(0.0, f64::max);
            let peak = (0..h as usize).map(row_ink).fold(0.0, f64::max);
            let rows: Vec<usize> = (0..h as usize)
                .filter(|&y| row_ink(y) >= 0.5 * peak)
                .collect();
            out.push(Blob {
                cols: start..=x - 1,
                top: rows[0],
                bottom: rows[rows.len() - 1],
            });
        }
        out
    }

    #[test]
    fn a_decimal_point_sits_on_the_digits_baseline() {
        // plotters' own text put the point of "1.0" a pixel up at 13 px ("1·0"). "1" and "."
        // both sit flat on the baseline (round digits overshoot it by design), so their lowest
        // rows must be the same.
        for size in [11, 12, 13, 14, 18, 24] {
            let b = blobs("1.1", size);
            assert_eq!(b.len(), 3, "{size} px: three glyphs expected, got {b:?}");
            let (one, point, again) = (b[0].bottom, b[1].bottom, b[2].bottom);
            assert!(
                one == point && again == point,
                "{size} px: lowest rows 1 {one}, . {point}, 1 {again}"
            );
        }
    }

    #[test]
    fn a_combining_accent_lands_on_its_letter() {
        // "τ̂": the circumflex (U+0302) over the tau, not after it (where plotters' own text
        // put it, over the next letter); then "d" as a control
        let b = blobs("\u{3c4}\u{302}d", 24);
        let alone = blobs("\u{3c4}d", 24);
        assert_eq!(b.len(), 2, "tau with its hat, then d: {b:?}");
        assert_eq!(alone.len(), 2, "tau, then d: {alone:?}");
        // the accent takes no room, and the d is untouched
        assert_eq!(b[1], alone[1], "d changed: {b:?} against {alone:?}");
        let (hat, tau) = (&b[0], &alone[0]);
        assert!(
            hat.top + 3 <= tau.top,
            "no accent above the tau: {hat:?} against {tau:?}"
        );
        assert!(
            hat.cols.start() + 2 >= *tau.cols.start() && *hat.cols.end() <= tau.cols.end() + 2,
            "the hat's columns {hat:?} are not over the tau's {tau:?}"
        );
    }
}
