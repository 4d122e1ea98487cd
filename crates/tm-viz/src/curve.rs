//! Cumulative error curves (fraction of points with error ≤ x), several series on one plot,
//! drawn with plotters into a bitmap; labels use the bitmap font of [`crate::sheet`].
use image::RgbImage;
use plotters::prelude::*;

use crate::sheet::draw_text;

/// One named curve.
pub struct Series {
    /// Legend label.
    pub label: String,
    /// Per-point errors (non-finite values count as never reached).
    pub errors: Vec<f32>,
}

/// Fraction of `errors` at or below each threshold in `xs`.
pub fn cumulative(errors: &[f32], xs: &[f32]) -> Vec<f32> {
    let mut sorted: Vec<f32> = errors.iter().copied().filter(|e| e.is_finite()).collect();
    sorted.sort_by(f32::total_cmp);
    let n = errors.len().max(1) as f32;
    xs.iter().map(|&x| sorted.partition_point(|&e| e <= x) as f32 / n).collect()
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

/// Plots the curves over `[0, x_max]`, 640×440 pixels.
pub fn plot(series: &[Series], x_max: f32, title: &str) -> RgbImage {
    let (w, h) = (640u32, 440u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let (left, bottom, top, right) = (56i32, 40i32, 30i32, 16i32);
    let xs: Vec<f32> = (0..=200).map(|i| x_max * i as f32 / 200.0).collect();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let plot_area = root.margin(top as u32, bottom as u32, left as u32, right as u32);
        let (pw, ph) = plot_area.dim_in_pixel();
        let to_px = |x: f32, y: f32| ((x / x_max * pw as f32) as i32, ((1.0 - y) * ph as f32) as i32);
        let grid = RGBColor(225, 225, 225);
        for i in 0..=5 {
            let (gx, _) = to_px(x_max * i as f32 / 5.0, 0.0);
            let (_, gy) = to_px(0.0, i as f32 / 5.0);
            let _ = plot_area.draw(&PathElement::new(vec![(gx, 0), (gx, ph as i32)], grid));
            let _ = plot_area.draw(&PathElement::new(vec![(0, gy), (pw as i32, gy)], grid));
        }
        let _ = plot_area.draw(&Rectangle::new([(0, 0), (pw as i32 - 1, ph as i32 - 1)], BLACK));
        for (k, s) in series.iter().enumerate() {
            let ys = cumulative(&s.errors, &xs);
            let pts: Vec<(i32, i32)> = xs.iter().zip(&ys).map(|(&x, &y)| to_px(x, y)).collect();
            let _ = plot_area.draw(&PathElement::new(pts, PALETTE[k % PALETTE.len()].stroke_width(2)));
        }
        let _ = root.present();
    }
    let mut img = RgbImage::from_raw(w, h, buf).expect("buffer size");
    draw_text(&mut img, title, left as u32, 8, 1, [0, 0, 0]);
    for i in 0..=5 {
        let x = x_max * i as f32 / 5.0;
        let px = left as u32 + ((w - left as u32 - right as u32) as f32 * i as f32 / 5.0) as u32;
        draw_text(&mut img, &format!("{x:.2}"), px.saturating_sub(16), h - bottom as u32 + 6, 1, [0, 0, 0]);
        let py = top as u32 + ((h - top as u32 - bottom as u32) as f32 * (1.0 - i as f32 / 5.0)) as u32;
        draw_text(&mut img, &format!("{:.1}", i as f32 / 5.0), 20, py.saturating_sub(4), 1, [0, 0, 0]);
    }
    draw_text(&mut img, "geodesic error", w / 2 - 56, h - 16, 1, [0, 0, 0]);
    for (k, s) in series.iter().enumerate() {
        let y = top as u32 + (h - top as u32 - bottom as u32) - 14 * (series.len() - k) as u32 - 4;
        let c = PALETTE[k % PALETTE.len()];
        for dx in 0..18 {
            for dy in 0..3 {
                img.put_pixel(w - 230 + dx, y + 3 + dy, image::Rgb([c.0, c.1, c.2]));
            }
        }
        let label: String = s.label.chars().take(24).collect();
        draw_text(&mut img, &label, w - 206, y, 1, [0, 0, 0]);
    }
    img
}

/// Line plot of `(x, y)` series: `left` series on a log-scaled left axis (losses), `right`
/// series on a linear right axis (validation errors), 640×440 pixels.
pub fn plot_lines(left: &[(String, Vec<(f32, f32)>)], right: &[(String, Vec<(f32, f32)>)], title: &str) -> RgbImage {
    let (w, h) = (640u32, 440u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let (ml, mb, mt, mr) = (56u32, 40u32, 30u32, 56u32);
    let all = left.iter().chain(right).flat_map(|s| s.1.iter().map(|p| p.0));
    let x_max = all.fold(1.0f32, f32::max);
    let ly: Vec<f32> = left.iter().flat_map(|s| s.1.iter().map(|p| p.1)).filter(|v| v.is_finite() && *v > 0.0).collect();
    let (l_lo, l_hi) = (
        ly.iter().copied().fold(f32::INFINITY, f32::min).log10().floor(),
        ly.iter().copied().fold(f32::NEG_INFINITY, f32::max).log10().ceil(),
    );
    let (l_lo, l_hi) = if l_lo.is_finite() && l_hi > l_lo { (l_lo, l_hi) } else { (0.0, 1.0) };
    let ry: Vec<f32> = right.iter().flat_map(|s| s.1.iter().map(|p| p.1)).filter(|v| v.is_finite()).collect();
    let r_hi = ry.iter().copied().fold(0.0f32, f32::max).max(1e-6) * 1.1;
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let area = root.margin(mt, mb, ml, mr);
        let (pw, ph) = area.dim_in_pixel();
        let px = |x: f32| (x / x_max * pw as f32) as i32;
        let _ = area.draw(&Rectangle::new([(0, 0), (pw as i32 - 1, ph as i32 - 1)], BLACK));
        for (k, (_, s)) in left.iter().enumerate() {
            let pts: Vec<(i32, i32)> = s
                .iter()
                .filter(|p| p.1 > 0.0 && p.1.is_finite())
                .map(|&(x, y)| (px(x), ((1.0 - (y.log10() - l_lo) / (l_hi - l_lo)) * ph as f32) as i32))
                .collect();
            let _ = area.draw(&PathElement::new(pts, PALETTE[k % PALETTE.len()].stroke_width(1)));
        }
        for (k, (_, s)) in right.iter().enumerate() {
            let c = PALETTE[(k + left.len()) % PALETTE.len()];
            let pts: Vec<(i32, i32)> = s.iter().map(|&(x, y)| (px(x), ((1.0 - y / r_hi) * ph as f32) as i32)).collect();
            let _ = area.draw(&PathElement::new(pts.clone(), c.stroke_width(2)));
            for p in pts {
                let _ = area.draw(&Circle::new(p, 3, c.filled()));
            }
        }
        let _ = root.present();
    }
    let mut img = RgbImage::from_raw(w, h, buf).expect("buffer size");
    draw_text(&mut img, title, ml, 8, 1, [0, 0, 0]);
    draw_text(&mut img, &format!("1e{l_lo}"), 4, h - mb - 4, 1, [0, 0, 0]);
    draw_text(&mut img, &format!("1e{l_hi}"), 4, mt, 1, [0, 0, 0]);
    if !right.is_empty() {
        draw_text(&mut img, &format!("{r_hi:.3}"), w - mr + 4, mt, 1, [0, 0, 0]);
        draw_text(&mut img, "0", w - mr + 4, h - mb - 4, 1, [0, 0, 0]);
    }
    draw_text(&mut img, &format!("step (max {x_max:.0})"), w / 2 - 60, h - 16, 1, [0, 0, 0]);
    for (k, (label, _)) in left.iter().chain(right).enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        let y = mt + 8 + 14 * k as u32;
        for dx in 0..18 {
            for dy in 0..3 {
                img.put_pixel(w - 250 + dx, y + 3 + dy, image::Rgb([c.0, c.1, c.2]));
            }
        }
        draw_text(&mut img, label, w - 226, y, 1, [0, 0, 0]);
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cumulative_fractions() {
        let e = [0.0, 0.1, 0.2, f32::NAN];
        assert_eq!(cumulative(&e, &[0.0, 0.1, 0.15, 1.0]), vec![0.25, 0.5, 0.5, 0.75]);
    }

    #[test]
    fn plot_draws_coloured_curves() {
        let img = plot(&[Series { label: "a".into(), errors: vec![0.01, 0.05, 0.1] }], 0.25, "t");
        assert!(img.pixels().any(|p| p.0 == [31, 119, 180]));
    }
}
