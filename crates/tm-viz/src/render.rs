//! Orthographic software rendering: triangles with Lambert shading, or depth-shaded splats for
//! clouds without faces, into an RGB image with a z-buffer.
use image::{Rgb, RgbImage};
use rayon::prelude::*;
use tm_geom::Point;

/// Where the camera stands, for a Y-up body facing +Z.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Camera {
    /// Looking at the front (from +Z).
    Front,
    /// From the body's left (+X).
    Side,
    /// From behind (−Z).
    Back,
    /// From the body's right (−X).
    OtherSide,
}

impl Camera {
    /// Screen right, screen up and towards-viewer axes in world coordinates.
    fn axes(self) -> ([f32; 3], [f32; 3], [f32; 3]) {
        match self {
            Camera::Front => ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]),
            Camera::Side => ([0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]),
            Camera::Back => ([-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]),
            Camera::OtherSide => ([0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]),
        }
    }

    /// The camera that sees the widest silhouette of Y-up `clouds` together: from the front
    /// when they are wider across X than deep along Z (a person facing +Z), from the side
    /// otherwise (an animal facing +Z).
    pub fn widest(clouds: &[&[Point]]) -> Camera {
        let extent = |axis: usize| {
            let (lo, hi) = clouds
                .iter()
                .flat_map(|c| c.iter())
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| (lo.min(p[axis]), hi.max(p[axis])));
            hi - lo
        };
        if extent(0) >= extent(2) {
            Camera::Front
        } else {
            Camera::Side
        }
    }

    /// [`Camera::widest`] and the view at right angles to it (front and side, or side and front).
    pub fn widest_and_across(clouds: &[&[Point]]) -> [Camera; 2] {
        match Camera::widest(clouds) {
            Camera::Front => [Camera::Front, Camera::Side],
            _ => [Camera::Side, Camera::Front],
        }
    }

    /// [`Camera::widest`] and the view from the opposite side (front and back, or both sides).
    pub fn widest_and_opposite(clouds: &[&[Point]]) -> [Camera; 2] {
        match Camera::widest(clouds) {
            Camera::Front => [Camera::Front, Camera::Back],
            _ => [Camera::Side, Camera::OtherSide],
        }
    }

    /// A short name for picture titles.
    pub fn name(self) -> &'static str {
        match self {
            Camera::Front => "front",
            Camera::Side => "side",
            Camera::Back => "back",
            Camera::OtherSide => "other side",
        }
    }
}

/// What to draw and how.
#[derive(Debug, Clone)]
pub struct View<'a> {
    /// Vertices.
    pub points: &'a [Point],
    /// Triangles (empty: draw splats).
    pub faces: &'a [[u32; 3]],
    /// Per-vertex colours (default: light grey).
    pub colors: Option<&'a [[u8; 3]]>,
    /// Camera.
    pub camera: Camera,
    /// Image width and height in pixels.
    pub size: (u32, u32),
    /// Fixed world bounds `(centre, half extent)` so several views share one scale; `None` fits.
    pub frame: Option<([f32; 3], f32)>,
}

fn dot(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Centre and half extent of a set of clouds (for a shared [`View::frame`]).
pub fn fit_frame(clouds: &[&[Point]]) -> ([f32; 3], f32) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for c in clouds {
        for p in c.iter().filter(|p| p.iter().all(|v| v.is_finite())) {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
    }
    if !lo[0].is_finite() {
        return ([0.0; 3], 1.0);
    }
    let centre = [0, 1, 2].map(|k| 0.5 * (lo[k] + hi[k]));
    let half = (0..3).map(|k| 0.5 * (hi[k] - lo[k])).fold(0.0f32, f32::max).max(1e-6);
    (centre, half)
}

/// Renders one view on a white background.
pub fn render(view: &View) -> RgbImage {
    let (w, h) = view.size;
    let mut img = RgbImage::from_pixel(w, h, Rgb([255, 255, 255]));
    let mut depth = vec![f32::NEG_INFINITY; (w * h) as usize];
    let (right, up, toward) = view.camera.axes();
    let (centre, half) = view.frame.unwrap_or_else(|| fit_frame(&[view.points]));
    let scale = 0.92 * (w.min(h) as f32) / (2.0 * half);
    let project = |p: &Point| {
        let q = [p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]];
        (w as f32 / 2.0 + scale * dot(&q, &right), h as f32 / 2.0 - scale * dot(&q, &up), dot(&q, &toward))
    };
    let screen: Vec<(f32, f32, f32)> = view.points.par_iter().map(project).collect();
    let grey = [200u8, 200, 200];
    let color = |i: usize| view.colors.and_then(|c| c.get(i).copied()).unwrap_or(grey);
    let light = {
        let l = [0.3f32, 0.5, 1.0];
        let n = dot(&l, &l).sqrt();
        [l[0] / n, l[1] / n, l[2] / n]
    };
    if !view.faces.is_empty() {
        for f in view.faces {
            let [a, b, c] = f.map(|i| i as usize);
            if a.max(b).max(c) >= screen.len() {
                continue;
            }
            let (pa, pb, pc) = (view.points[a], view.points[b], view.points[c]);
            let u = [pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]];
            let v = [pc[0] - pa[0], pc[1] - pa[1], pc[2] - pa[2]];
            let n = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
            let len = dot(&n, &n).sqrt();
            if len == 0.0 || !len.is_finite() {
                continue;
            }
            // Camera-space normal; two-sided lighting.
            let nc = [dot(&n, &right) / len, dot(&n, &up) / len, dot(&n, &toward) / len];
            let shade = 0.25 + 0.75 * dot(&nc, &light).abs();
            let (sa, sb, sc) = (screen[a], screen[b], screen[c]);
            let (ca, cb, cc) = (color(a), color(b), color(c));
            let min_x = sa.0.min(sb.0).min(sc.0).floor().max(0.0) as i64;
            let max_x = sa.0.max(sb.0).max(sc.0).ceil().min(w as f32 - 1.0) as i64;
            let min_y = sa.1.min(sb.1).min(sc.1).floor().max(0.0) as i64;
            let max_y = sa.1.max(sb.1).max(sc.1).ceil().min(h as f32 - 1.0) as i64;
            let area = (sb.0 - sa.0) * (sc.1 - sa.1) - (sb.1 - sa.1) * (sc.0 - sa.0);
            if area.abs() < 1e-12 {
                continue;
            }
            for y in min_y..=max_y {
                for x in min_x..=max_x {
                    let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
                    let w0 = ((sb.0 - px) * (sc.1 - py) - (sb.1 - py) * (sc.0 - px)) / area;
                    let w1 = ((sc.0 - px) * (sa.1 - py) - (sc.1 - py) * (sa.0 - px)) / area;
                    let w2 = 1.0 - w0 - w1;
                    if w0 < -1e-4 || w1 < -1e-4 || w2 < -1e-4 {
                        continue;
                    }
                    let z = w0 * sa.2 + w1 * sb.2 + w2 * sc.2;
                    let k = (y as u32 * w + x as u32) as usize;
                    if z > depth[k] {
                        depth[k] = z;
                        let rgb = [0, 1, 2]
                            .map(|q| ((w0 * ca[q] as f32 + w1 * cb[q] as f32 + w2 * cc[q] as f32) * shade).clamp(0.0, 255.0) as u8);
                        img.put_pixel(x as u32, y as u32, Rgb(rgb));
                    }
                }
            }
        }
    } else {
        // Splats: radius from the point density, darker with depth.
        let n = view.points.len().max(1) as f32;
        let radius = (1.6 * (w.min(h) as f32) / n.sqrt() * 0.28).clamp(1.0, 6.0);
        let r = radius.ceil() as i64;
        let (zmin, zmax) = screen.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), s| (a.min(s.2), b.max(s.2)));
        for (i, s) in screen.iter().enumerate() {
            if !s.0.is_finite() || !s.1.is_finite() {
                continue;
            }
            let t = if zmax > zmin { (s.2 - zmin) / (zmax - zmin) } else { 1.0 };
            let shade = 0.55 + 0.45 * t;
            let c = color(i);
            for dy in -r..=r {
                for dx in -r..=r {
                    let d2 = (dx * dx + dy * dy) as f32;
                    if d2 > radius * radius {
                        continue;
                    }
                    let (x, y) = (s.0 as i64 + dx, s.1 as i64 + dy);
                    if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
                        continue;
                    }
                    let z = s.2 + (radius * radius - d2).sqrt() / scale;
                    let k = (y as u32 * w + x as u32) as usize;
                    if z > depth[k] {
                        depth[k] = z;
                        let edge = 1.0 - 0.35 * d2 / (radius * radius);
                        let rgb = c.map(|q| (q as f32 * shade * edge).clamp(0.0, 255.0) as u8);
                        img.put_pixel(x as u32, y as u32, Rgb(rgb));
                    }
                }
            }
        }
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sphere_renders_as_a_disc() {
        let s = tm_geom::fixtures::icosphere(3);
        let img = render(&View { points: &s.points, faces: &s.faces, colors: None, camera: Camera::Front, size: (100, 100), frame: None });
        let centre = img.get_pixel(50, 50).0;
        let corner = img.get_pixel(2, 2).0;
        assert_eq!(corner, [255, 255, 255]);
        assert!(centre[0] < 255 && centre[0] > 100, "{centre:?}");
        // Drawn area ≈ π r² with r = 46 px.
        let filled = img.pixels().filter(|p| p.0 != [255, 255, 255]).count() as f32;
        let expect = std::f32::consts::PI * 46.0 * 46.0;
        assert!((filled / expect - 1.0).abs() < 0.06, "{filled} vs {expect}");
    }

    #[test]
    fn the_widest_silhouette_comes_first() {
        // A person (wider than deep) is seen from the front, an animal (longer than wide) from
        // the side; the views look along perpendicular or opposite directions.
        let box_of = |w: f32, d: f32| -> Vec<Point> { vec![[-w, 0.0, -d], [w, 1.0, d]] };
        let (person, animal) = (box_of(0.25, 0.12), box_of(0.15, 0.6));
        assert_eq!(Camera::widest_and_across(&[&person]), [Camera::Front, Camera::Side]);
        assert_eq!(Camera::widest_and_opposite(&[&person]), [Camera::Front, Camera::Back]);
        assert_eq!(Camera::widest_and_across(&[&animal]), [Camera::Side, Camera::Front]);
        assert_eq!(Camera::widest_and_opposite(&[&animal]), [Camera::Side, Camera::OtherSide]);
        for c in [Camera::Front, Camera::Side, Camera::Back, Camera::OtherSide] {
            let (r, u, v) = c.axes();
            assert!((dot(&r, &u).abs() + dot(&r, &v).abs() + dot(&u, &v).abs()) < 1e-6, "{c:?}: orthonormal");
            // Right-handed: right × up = towards the viewer.
            let cross = [r[1] * u[2] - r[2] * u[1], r[2] * u[0] - r[0] * u[2], r[0] * u[1] - r[1] * u[0]];
            assert_eq!(cross, v, "{c:?}");
        }
    }

    #[test]
    fn nearer_surface_wins_the_depth_test() {
        // Two squares, the red one nearer the front camera.
        let pts = vec![
            [-1.0, -1.0, 0.0],
            [1.0, -1.0, 0.0],
            [1.0, 1.0, 0.0],
            [-1.0, 1.0, 0.0],
            [-1.0, -1.0, 0.5],
            [1.0, -1.0, 0.5],
            [1.0, 1.0, 0.5],
            [-1.0, 1.0, 0.5],
        ];
        let faces = vec![[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]];
        let colors = vec![[0, 0, 255]; 4].into_iter().chain(vec![[255, 0, 0]; 4]).collect::<Vec<_>>();
        let front =
            render(&View { points: &pts, faces: &faces, colors: Some(&colors), camera: Camera::Front, size: (40, 40), frame: None });
        let back = render(&View { points: &pts, faces: &faces, colors: Some(&colors), camera: Camera::Back, size: (40, 40), frame: None });
        assert!(front.get_pixel(20, 20).0[0] > front.get_pixel(20, 20).0[2]);
        assert!(back.get_pixel(20, 20).0[2] > back.get_pixel(20, 20).0[0]);
    }
}
