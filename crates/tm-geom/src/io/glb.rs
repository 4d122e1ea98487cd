//! Binary glTF 2.0 (`.glb`), through the `gltf` crate: one mesh of positions, triangles (none:
//! a point cloud), unit normals (the mesh's, or computed from its triangles), per-vertex colours
//! (`COLOR_0`, normalised bytes) and texture coordinates (`TEXCOORD_0`). glTF stores 32-bit
//! floats: a shape with an [`Mesh::origin`] keeps its points relative to it and the origin as its
//! node's translation. Reading takes every triangle or point primitive of every mesh, with the
//! translation of the node that holds it.
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::Path;

use gltf::json;
use json::validation::Checked::Valid;
use json::validation::USize64;

use crate::error::IoError;
use crate::mesh::{vertex_normals, Mesh};

/// Appends `bytes` to `bin` as a buffer view (4-byte aligned) and returns its index.
fn view(root: &mut json::Root, bin: &mut Vec<u8>, bytes: &[u8], target: json::buffer::Target) -> json::Index<json::buffer::View> {
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let offset = bin.len();
    bin.extend_from_slice(bytes);
    root.push(json::buffer::View {
        buffer: json::Index::new(0),
        byte_length: USize64::from(bytes.len()),
        byte_offset: Some(USize64::from(offset)),
        byte_stride: None,
        extensions: Default::default(),
        extras: Default::default(),
        name: None,
        target: Some(Valid(target)),
    })
}

#[allow(clippy::too_many_arguments)]
fn accessor(
    root: &mut json::Root,
    view: json::Index<json::buffer::View>,
    count: usize,
    component: json::accessor::ComponentType,
    type_: json::accessor::Type,
    normalized: bool,
    bounds: Option<([f32; 3], [f32; 3])>,
) -> json::Index<json::Accessor> {
    root.push(json::Accessor {
        buffer_view: Some(view),
        byte_offset: None,
        count: USize64::from(count),
        component_type: Valid(json::accessor::GenericComponentType(component)),
        extensions: Default::default(),
        extras: Default::default(),
        type_: Valid(type_),
        min: bounds.map(|b| json::Value::from(b.0.to_vec())),
        max: bounds.map(|b| json::Value::from(b.1.to_vec())),
        name: None,
        normalized,
        sparse: None,
    })
}

fn floats(values: impl Iterator<Item = f32>) -> Vec<u8> {
    values.flat_map(f32::to_le_bytes).collect()
}

/// Encodes a mesh as a `.glb` file.
///
/// # Errors
/// A mesh too large for glTF's 32-bit lengths.
pub fn encode(mesh: &Mesh, path: &Path) -> Result<Vec<u8>, IoError> {
    use json::accessor::{ComponentType as C, Type as T};
    use json::buffer::Target::{ArrayBuffer, ElementArrayBuffer};
    let n = mesh.points.len();
    let mut root = json::Root::default();
    let mut bin = Vec::with_capacity(n * 40 + mesh.faces.len() * 12);
    let mut attributes = BTreeMap::new();
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for p in &mesh.points {
        for c in 0..3 {
            lo[c] = lo[c].min(p[c]);
            hi[c] = hi[c].max(p[c]);
        }
    }
    let v = view(&mut root, &mut bin, &floats(mesh.points.iter().flatten().copied()), ArrayBuffer);
    attributes.insert(Valid(json::mesh::Semantic::Positions), accessor(&mut root, v, n, C::F32, T::Vec3, false, Some((lo, hi))));
    // Unit normals: the mesh's where they have a length, else its triangles'.
    let computed;
    let normals = match (&mesh.normals, mesh.faces.is_empty()) {
        (Some(nr), _) => Some(nr),
        (None, false) => {
            computed = vertex_normals(&mesh.points, &mesh.faces);
            Some(&computed)
        }
        (None, true) => None,
    };
    if let Some(nr) = normals {
        let unit = nr.iter().map(|v| {
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if l > 1e-12 && l.is_finite() {
                [v[0] / l, v[1] / l, v[2] / l]
            } else {
                [0.0, 1.0, 0.0]
            }
        });
        let v = view(&mut root, &mut bin, &floats(unit.flatten()), ArrayBuffer);
        attributes.insert(Valid(json::mesh::Semantic::Normals), accessor(&mut root, v, n, C::F32, T::Vec3, false, None));
    }
    if let Some(colors) = &mesh.colors {
        // RGBA bytes, alpha 255: four bytes a vertex keep the attribute 4-byte aligned, as glTF
        // asks of vertex attributes.
        let mut bytes = Vec::with_capacity(n * 4);
        for c in colors {
            bytes.extend_from_slice(&[c[0], c[1], c[2], 255]);
        }
        let v = view(&mut root, &mut bin, &bytes, ArrayBuffer);
        attributes.insert(Valid(json::mesh::Semantic::Colors(0)), accessor(&mut root, v, n, C::U8, T::Vec4, true, None));
    }
    if let Some(uvs) = &mesh.uvs {
        let v = view(&mut root, &mut bin, &floats(uvs.iter().flatten().copied()), ArrayBuffer);
        attributes.insert(Valid(json::mesh::Semantic::TexCoords(0)), accessor(&mut root, v, n, C::F32, T::Vec2, false, None));
    }
    let indices = (!mesh.faces.is_empty()).then(|| {
        let bytes: Vec<u8> = mesh.faces.iter().flatten().flat_map(|i| i.to_le_bytes()).collect();
        let v = view(&mut root, &mut bin, &bytes, ElementArrayBuffer);
        accessor(&mut root, v, mesh.faces.len() * 3, C::U32, T::Scalar, false, None)
    });
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    root.push(json::Buffer {
        byte_length: USize64::from(bin.len()),
        extensions: Default::default(),
        extras: Default::default(),
        name: None,
        uri: None,
    });
    let mode = if mesh.faces.is_empty() { json::mesh::Mode::Points } else { json::mesh::Mode::Triangles };
    let primitive = json::mesh::Primitive {
        attributes,
        extensions: Default::default(),
        extras: Default::default(),
        indices,
        material: None,
        mode: Valid(mode),
        targets: None,
    };
    let mesh_index = root.push(json::Mesh {
        extensions: Default::default(),
        extras: Default::default(),
        name: None,
        primitives: vec![primitive],
        weights: None,
    });
    let translation = mesh.has_origin().then(|| mesh.origin.map(|c| c as f32));
    let node = root.push(json::Node { mesh: Some(mesh_index), translation, ..Default::default() });
    let scene = root.push(json::Scene { extensions: Default::default(), extras: Default::default(), name: None, nodes: vec![node] });
    root.scene = Some(scene);
    let text = json::serialize::to_string(&root).map_err(|e| IoError::invalid(path, format!("glTF JSON: {e}")))?;
    let too_big = || IoError::invalid(path, "too large for a .glb file (4 GB)");
    let length = u32::try_from(12 + 8 + text.len().div_ceil(4) * 4 + 8 + bin.len()).map_err(|_| too_big())?;
    let glb = gltf::binary::Glb {
        header: gltf::binary::Header { magic: *b"glTF", version: 2, length },
        json: Cow::Owned(text.into_bytes()),
        bin: Some(Cow::Owned(bin)),
    };
    glb.to_vec().map_err(|e| IoError::invalid(path, format!("glTF container: {e}")))
}

/// Parses a `.glb` (or `.gltf` with embedded buffers) file.
///
/// # Errors
/// Not glTF, buffers that are not in the file, a primitive without positions, bad indices.
pub fn parse(bytes: &[u8], path: &Path) -> Result<Mesh, IoError> {
    let gltf = gltf::Gltf::from_slice(bytes).map_err(|e| IoError::invalid(path, format!("not a glTF file: {e}")))?;
    let blob = gltf.blob.as_deref();
    let mut mesh = Mesh::default();
    let mut positions: Vec<[f64; 3]> = Vec::new();
    let (mut colors, mut uvs, mut normals) = (Vec::new(), Vec::new(), Vec::new());
    let (mut any_color, mut any_uv, mut any_normal) = (false, false, false);
    let nodes: Vec<gltf::Node> = gltf.nodes().filter(|n| n.mesh().is_some()).collect();
    for node in nodes {
        let (t, _, _) = node.transform().decomposed();
        let m = node.mesh().expect("filtered");
        for primitive in m.primitives() {
            use gltf::mesh::Mode;
            if !matches!(primitive.mode(), Mode::Triangles | Mode::Points) {
                continue;
            }
            let reader = primitive.reader(|buffer| match buffer.source() {
                gltf::buffer::Source::Bin => blob,
                gltf::buffer::Source::Uri(_) => None,
            });
            let Some(pos) = reader.read_positions() else {
                return Err(IoError::invalid(path, "a primitive without positions (or its buffer is not in the file)"));
            };
            let base = positions.len();
            positions.extend(pos.map(|p| [0, 1, 2].map(|c| p[c] as f64 + t[c] as f64)));
            let count = positions.len() - base;
            match reader.read_colors(0) {
                Some(c) => {
                    any_color = true;
                    colors.extend(c.into_rgb_u8());
                }
                None => colors.extend(std::iter::repeat_n([255, 255, 255], count)),
            }
            match reader.read_tex_coords(0) {
                Some(uv) => {
                    any_uv = true;
                    uvs.extend(uv.into_f32());
                }
                None => uvs.extend(std::iter::repeat_n([0.0, 0.0], count)),
            }
            match reader.read_normals() {
                Some(nr) => {
                    any_normal = true;
                    normals.extend(nr);
                }
                None => normals.extend(std::iter::repeat_n([0.0, 0.0, 0.0], count)),
            }
            if primitive.mode() == Mode::Triangles {
                let idx: Vec<u32> = match reader.read_indices() {
                    Some(i) => i.into_u32().collect(),
                    None => (0..count as u32).collect(),
                };
                if !idx.len().is_multiple_of(3) {
                    return Err(IoError::invalid(path, format!("{} triangle indices, not a multiple of 3", idx.len())));
                }
                if let Some(&bad) = idx.iter().find(|&&i| i as usize >= count) {
                    return Err(IoError::invalid(path, format!("triangle index {bad} outside the primitive's {count} vertices")));
                }
                mesh.faces.extend(idx.chunks_exact(3).map(|f| [0, 1, 2].map(|k| f[k] + base as u32)));
            }
        }
    }
    if positions.is_empty() {
        return Err(IoError::invalid(path, "no mesh with positions in the file"));
    }
    let placed = Mesh::from_positions(&positions);
    (mesh.points, mesh.origin) = (placed.points, placed.origin);
    mesh.colors = any_color.then_some(colors);
    mesh.uvs = any_uv.then_some(uvs);
    mesh.normals = any_normal.then_some(normals);
    Ok(mesh)
}
