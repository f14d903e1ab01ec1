//! Preview strips of rendered frames: RGB on top, colour-mapped depth below, for the
//! documentation images under `docs/` and for eyeballing a new scene.

use super::render::RenderedFrame;
use crate::eval::plot::depth_preview_rgb;

/// Lays frames side by side, RGB above colour-mapped depth (the same map as
/// `dpvo run`'s previews, [`depth_preview_rgb`]): `(width, height, rgb)`.
/// All frames must share one size.
pub fn strip(frames: &[RenderedFrame]) -> (u32, u32, Vec<u8>) {
    let (w, h) = (frames[0].width as usize, frames[0].height as usize);
    let sw = w * frames.len();
    let mut out = vec![0u8; sw * 2 * h * 3];
    for (k, f) in frames.iter().enumerate() {
        assert_eq!((f.width as usize, f.height as usize), (w, h), "frames differ in size");
        let colours = depth_preview_rgb(&f.depth, w, h);
        for v in 0..h {
            for u in 0..w {
                let src = (v * w + u) * 3;
                let top = (v * sw + k * w + u) * 3;
                out[top..top + 3].copy_from_slice(&f.rgb[src..src + 3]);
                let bottom = ((v + h) * sw + k * w + u) * 3;
                out[bottom..bottom + 3].copy_from_slice(&colours[src..src + 3]);
            }
        }
    }
    (sw as u32, 2 * h as u32, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strip_puts_rgb_above_depth() {
        let f = RenderedFrame { width: 2, height: 1, rgb: vec![1, 2, 3, 4, 5, 6], depth: vec![1.0, 0.0] };
        let (w, h, px) = strip(&[f.clone(), f]);
        assert_eq!((w, h, px.len()), (4, 2, 24));
        assert_eq!(&px[6..9], &[1, 2, 3]);
        // Bottom row: the frame's depth colours, the missing value black.
        assert_eq!(&px[12..18], &depth_preview_rgb(&[1.0, 0.0], 2, 1)[..]);
        assert_eq!(&px[15..18], &[0, 0, 0]);
    }
}
