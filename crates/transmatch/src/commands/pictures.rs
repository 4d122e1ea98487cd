//! Pictures shared by eval, demo and render: correspondence colours through a map, error heat
//! maps, front views of several shapes at one scale.
use tm_geom::{Mesh, Point};
use tm_viz::render::{fit_frame, render, Camera, View};
use tm_viz::Panel;

/// Panel size for one shape.
pub const PANEL: (u32, u32) = (260, 320);

/// Renders `shapes` (mesh, colours, title) from `camera`, all at one scale.
/// A shape to draw: the mesh, its optional per-point colours and a title.
pub type Shown<'a> = (&'a Mesh, Option<&'a [[u8; 3]]>, String);

pub fn panels(shapes: &[Shown], camera: Camera) -> Vec<Panel> {
    let clouds: Vec<&[Point]> = shapes.iter().map(|s| s.0.points.as_slice()).collect();
    // Shapes sit side by side, each framed on its own centre but at a common scale.
    let half = clouds.iter().map(|c| fit_frame(&[c]).1).fold(0.0f32, f32::max);
    shapes
        .iter()
        .map(|(mesh, colors, title)| {
            let (centre, _) = fit_frame(&[&mesh.points]);
            let view = View { points: &mesh.points, faces: &mesh.faces, colors: *colors, camera, size: PANEL, frame: Some((centre, half)) };
            Panel { title: title.clone(), image: render(&view) }
        })
        .collect()
}

/// A's colours through a map into B: point i of A takes B's reference colour at `map[i]`.
pub fn colors_through(b: &[Point], map: &[Option<usize>]) -> Vec<[u8; 3]> {
    tm_viz::correspondence_colors(b, map)
}
