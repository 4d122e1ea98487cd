//! Round trips, malformed inputs and a fuzz-style sweep for every reader.
use std::path::Path;

use proptest::prelude::*;
use rand::{Rng, SeedableRng};

use super::*;
use crate::mesh::Mesh;

fn roundtrip(mesh: &Mesh, format: Format) -> Mesh {
    let p = Path::new("mem");
    let bytes = encode_shape(mesh, format, p).unwrap();
    // Compared as positions: a single point is read relative to itself.
    parse_shape(&bytes, format, p).unwrap().rebased(mesh.origin)
}

fn err_of(text: &[u8], format: Format) -> String {
    match parse_shape(text, format, Path::new("bad.file")) {
        Ok(m) => panic!("expected an error, got {} points", m.len()),
        Err(e) => e.to_string(),
    }
}

fn arb_mesh(attrs: bool) -> impl Strategy<Value = Mesh> {
    (1usize..40, any::<u64>()).prop_map(move |(n, seed)| {
        let mut r = rand::rngs::StdRng::seed_from_u64(seed);
        let mut points: Vec<[f32; 3]> = (0..n).map(|_| [r.random_range(-1e3..1e3), r.random::<f32>(), -r.random::<f32>() * 1e-3]).collect();
        // Spread over ±1e3, so that the shape is not far from the origin for its size (those are
        // stored relative to their centre and checked as positions below).
        if n >= 2 {
            (points[0][0], points[1][0]) = (-1e3, 1e3);
        }
        let faces = (0..n / 2).map(|_| [r.random_range(0..n as u32), r.random_range(0..n as u32), r.random_range(0..n as u32)]).collect();
        Mesh {
            faces,
            colors: attrs.then(|| (0..n).map(|_| [r.random(), r.random(), r.random()]).collect()),
            normals: attrs.then(|| (0..n).map(|_| [r.random(), r.random(), r.random()]).collect()),
            uvs: attrs.then(|| (0..n).map(|_| [r.random(), r.random()]).collect()),
            points,
            origin: [0.0; 3],
        }
    })
}

proptest! {
    #[test]
    fn ply_roundtrips_all_encodings(mesh in arb_mesh(true)) {
        for enc in [ply::Encoding::Ascii, ply::Encoding::BinaryLittleEndian, ply::Encoding::BinaryBigEndian] {
            let back = ply::parse(&ply::encode(&mesh, enc), Path::new("m.ply")).unwrap().rebased(mesh.origin);
            prop_assert_eq!(&back, &mesh);
        }
    }

    #[test]
    fn obj_roundtrips_with_uv_and_normals(mesh in arb_mesh(true)) {
        let back = roundtrip(&mesh, Format::Obj);
        prop_assert_eq!(&back.points, &mesh.points);
        prop_assert_eq!(&back.faces, &mesh.faces);
        prop_assert_eq!(&back.colors, &mesh.colors);
        // Vertices used by no face get no uv/normal from the file: compare the used ones.
        let used: std::collections::HashSet<u32> = mesh.faces.iter().flatten().copied().collect();
        for &v in &used {
            prop_assert_eq!(back.uvs.as_ref().unwrap()[v as usize], mesh.uvs.as_ref().unwrap()[v as usize]);
            prop_assert_eq!(back.normals.as_ref().unwrap()[v as usize], mesh.normals.as_ref().unwrap()[v as usize]);
        }
    }

    #[test]
    fn off_xyz_csv_npy_roundtrip(mesh in arb_mesh(false)) {
        let off = roundtrip(&mesh, Format::Off);
        prop_assert_eq!(&off.points, &mesh.points);
        prop_assert_eq!(&off.faces, &mesh.faces);
        for f in [Format::Xyz, Format::Csv, Format::Npy] {
            prop_assert_eq!(&roundtrip(&mesh, f).points, &mesh.points);
        }
    }
}

#[test]
fn coff_keeps_colours() {
    let mesh = Mesh { colors: Some(vec![[1, 2, 3], [250, 0, 9]]), ..Mesh::from_points(vec![[0.0; 3], [1.0; 3]]) };
    assert_eq!(roundtrip(&mesh, Format::Off), mesh);
}

#[test]
fn ply_reads_polygons_doubles_and_extra_elements() {
    let text = b"ply\nformat ascii 1.0\ncomment hi\nelement vertex 4\nproperty double x\nproperty double y\nproperty double z\nproperty float confidence\nelement face 1\nproperty list uchar uint vertex_index\nelement edge 1\nproperty int a\nproperty int b\nend_header\n0 0 0 1\n1 0 0 1\n1 1 0 1\n0 1 0 1\n4 0 1 2 3\n0 1\n";
    let m = parse_shape(text, Format::Ply, Path::new("q.ply")).unwrap();
    assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
    assert_eq!(m.points[2], [1.0, 1.0, 0.0]);
}

#[test]
fn obj_slash_forms_and_negative_indices() {
    let text = b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0.5 0.5\nvn 0 0 1\nf 1/1/1 2//1 3/1 -1\n";
    let m = parse_shape(text, Format::Obj, Path::new("q.obj")).unwrap();
    assert_eq!(m.faces, vec![[0, 1, 2], [0, 2, 3]]);
    assert_eq!(m.uvs.unwrap()[2], [0.5, 0.5]);
    assert_eq!(m.normals.unwrap()[1], [0.0, 0.0, 1.0]);
}

#[test]
fn off_with_zero_faces_and_counts_on_header_line() {
    let m = parse_shape(b"OFF 2 0 0\n0 0 0\n1 2 3\n", Format::Off, Path::new("a.off")).unwrap();
    assert_eq!(m.points, vec![[0.0; 3], [1.0, 2.0, 3.0]]);
    assert!(m.faces.is_empty());
}

#[test]
fn csv_with_header_and_extra_columns() {
    let m = parse_shape(b"x,y,z,label\n1,2,3,7\n4,5,6,8\n", Format::Csv, Path::new("a.csv")).unwrap();
    assert_eq!(m.points, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
}

#[test]
fn a_non_finite_first_point_is_refused_not_taken_for_a_header() {
    for first in ["nan 0 0", "inf inf inf", "-Infinity 1 2", "NaN,1,2"] {
        let text = format!("{first}\n1 2 3\n4 5 6\n");
        let e = parse_shape(text.as_bytes(), Format::Xyz, Path::new("a.xyz")).unwrap_err().to_string();
        assert!(e.contains("a.xyz") && e.contains("line 1"), "{first}: {e}");
    }
    let m = parse_shape(b"X Y Z\n1 2 3\n", Format::Xyz, Path::new("a.xyz")).unwrap();
    assert_eq!(m.points.len(), 1);
}

#[test]
fn obj_vertex_colours_are_judged_as_one_colour() {
    let m = parse_shape(b"v 0 0 0 1 0.5 0\nv 1 0 0 1 1 1\nv 0 1 0 0 0 0\nv 0 0 1 255 128 0\n", Format::Obj, Path::new("c.obj")).unwrap();
    assert_eq!(m.colors.unwrap(), vec![[255, 128, 0], [255, 255, 255], [0, 0, 0], [255, 128, 0]]);
    assert!(parse_shape(b"v 0 0 0 1.5 0 0\n", Format::Obj, Path::new("c.obj")).is_err());
}

#[test]
fn npy_f64_and_fortran_order() {
    let mut header = "{'descr': '<f8', 'fortran_order': True, 'shape': (2, 3), }".to_string();
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    for v in [1.0f64, 4.0, 2.0, 5.0, 3.0, 6.0] {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    let m = parse_shape(&bytes, Format::Npy, Path::new("a.npy")).unwrap();
    assert_eq!(m.points, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
}

#[test]
fn malformed_inputs_name_file_and_line() {
    let ply_head = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
    let cases: Vec<(&[u8], Format, &str)> = vec![
        (b"", Format::Ply, "end_header"),
        (b"", Format::Off, "empty file"),
        (b"", Format::Xyz, "need at least 1 points"),
        (b"", Format::Obj, "need at least 1 points"),
        (b"", Format::Npy, "bad magic"),
        (b"1 2\n", Format::Xyz, "line 1: missing z"),
        (b"1 2 3\n1 nan 3\n", Format::Xyz, "line 2: coordinate is NaN"),
        (b"1 2 3\n1 inf 3\n", Format::Xyz, "line 2: coordinate is NaN"),
        (b"OFF\n3 1 0\n0 0 0\n1 0 0\n", Format::Off, "expected 3 vertices, found 2"),
        (b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", Format::Off, "line 6: face index 7 out of range"),
        (b"OFF\nx 1 0\n", Format::Off, "line 2: cannot read vertex count"),
        (b"v 0 0 0\nf 1 2 3\n", Format::Obj, "line 2: vertex index 2 out of range"),
        (b"v 0 0 zz\n", Format::Obj, "line 1: cannot read z"),
        (b"ply\nformat ascii 1.0\nelement vertex 1000000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n", Format::Ply, "truncated"),
        (b"ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000\nproperty float x\nproperty float y\nproperty float z\nend_header\n\0\0\0\0", Format::Ply, "truncated"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n0\n", Format::Ply, "lacks x, y or z"),
        (b"ply\nformat ascii 2.0\nfoo\n", Format::Ply, "line 3: unexpected header keyword"),
        (b"OFF\n1000000000000 0 0\n", Format::Off, "truncated"),
    ];
    for (text, format, expect) in cases {
        let e = err_of(text, format);
        assert!(e.starts_with("bad.file"), "{e}");
        assert!(e.contains(expect), "expected {expect:?} in {e:?}");
    }
    let bad_face = format!("{ply_head}0 0 0\n1 1 1\n3 0 1 5\n");
    assert!(err_of(bad_face.as_bytes(), Format::Ply).contains("line 12: face index 5 out of range"));
    let nan = format!("{ply_head}0 0 0\nnan 1 1\n3 0 1 1\n");
    assert!(err_of(nan.as_bytes(), Format::Ply).contains("line 11: coordinate is NaN"));
    let short = format!("{ply_head}0 0 0\n");
    assert!(err_of(short.as_bytes(), Format::Ply).contains("truncated"));
    // Wrong NPY shape and dtype.
    let wrong = npy::encode_f32(&[0.0; 8], &[2, 4]);
    assert!(err_of(&wrong, Format::Npy).contains("not [n, 3]"));
    let mut int = npy::encode_f32(&[0.0; 6], &[2, 3]);
    let at = int.windows(3).position(|w| w == b"<f4").unwrap();
    int[at + 1..at + 3].copy_from_slice(b"i4");
    assert!(err_of(&int, Format::Npy).contains("not supported"));
    let truncated = npy::encode_f32(&[0.0; 6], &[2, 3]);
    assert!(err_of(&truncated[..truncated.len() - 1], Format::Npy).contains("truncated"));
}

#[test]
fn binary_ply_truncated_inside_a_face() {
    let mesh = crate::fixtures::tetrahedron();
    let bytes = ply::encode(&mesh, ply::Encoding::BinaryLittleEndian);
    for cut in [bytes.len() - 1, bytes.len() - 7, bytes.len() - 40] {
        let e = ply::parse(&bytes[..cut], Path::new("t.ply")).unwrap_err().to_string();
        assert!(e.contains("truncated"), "{e}");
    }
}

/// Random and mutated bytes through every reader: errors are fine, panics and hangs are not.
#[test]
fn fuzz_readers_never_panic() {
    let mut r = rand::rngs::StdRng::seed_from_u64(7);
    let seeds: Vec<(Format, Vec<u8>)> = {
        let tet = crate::fixtures::tetrahedron();
        let colored = Mesh {
            colors: Some(vec![[1, 2, 3]; 4]),
            uvs: Some(vec![[0.5, 0.5]; 4]),
            normals: Some(vec![[0.0, 0.0, 1.0]; 4]),
            ..tet.clone()
        };
        vec![
            (Format::Ply, ply::encode(&colored, ply::Encoding::Ascii)),
            (Format::Ply, ply::encode(&colored, ply::Encoding::BinaryLittleEndian)),
            (Format::Ply, ply::encode(&colored, ply::Encoding::BinaryBigEndian)),
            (Format::Obj, obj::encode(&colored)),
            (Format::Off, off::encode(&colored)),
            (Format::Xyz, xyz::encode(&tet, b' ')),
            (Format::Csv, xyz::encode(&tet, b',')),
            (Format::Npy, npy::encode(&tet.points)),
        ]
    };
    let start = std::time::Instant::now();
    let mut runs = 0;
    for (format, seed) in &seeds {
        for _ in 0..1500 {
            let mut bytes = seed.clone();
            match r.random_range(0..4) {
                0 => {
                    let n = r.random_range(1..8);
                    for _ in 0..n {
                        let i = r.random_range(0..bytes.len());
                        bytes[i] = r.random();
                    }
                }
                1 => bytes.truncate(r.random_range(0..bytes.len())),
                2 => {
                    // Replace a digit run with a huge number (counts, indices).
                    if let Some(i) = bytes.iter().position(|b| b.is_ascii_digit()) {
                        let j = r.random_range(i..bytes.len());
                        if bytes[j].is_ascii_digit() {
                            bytes.splice(j..j + 1, b"99999999999".iter().copied());
                        }
                    }
                }
                _ => bytes = (0..r.random_range(0..200)).map(|_| r.random()).collect(),
            }
            let _ = parse_shape(&bytes, *format, Path::new("fuzz"));
            runs += 1;
        }
    }
    assert_eq!(runs, 12000);
    assert!(start.elapsed().as_secs() < 60, "fuzzing took {:?}", start.elapsed());
}

#[test]
fn write_is_atomic_and_unknown_extension_fails() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("a.ply");
    write_shape(&path, &crate::fixtures::tetrahedron()).unwrap();
    assert_eq!(read_shape(&path).unwrap(), crate::fixtures::tetrahedron());
    // An invalid mesh is refused and the existing file survives untouched.
    let bad = Mesh { faces: vec![[0, 1, 9]], ..crate::fixtures::tetrahedron() };
    assert!(write_shape(&path, &bad).is_err());
    assert_eq!(read_shape(&path).unwrap(), crate::fixtures::tetrahedron());
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no temp file left");
    assert!(matches!(write_shape(&dir.path().join("a.stl"), &bad), Err(IoError::UnknownFormat { .. })));
    assert!(read_shape(&dir.path().join("missing.ply")).unwrap_err().to_string().contains("missing.ply"));
}

#[test]
fn temporaries_of_killed_writers_are_cleaned_up() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("out.ply");
    // A writer killed between write and rename (process 4 000 000 000 is gone), and one alive.
    let stale = dir.path().join(".out.ply.4000000000.tmp");
    let alive = dir.path().join(format!(".out.ply.{}.tmp", std::os::unix::process::parent_id()));
    let other = dir.path().join(".other.ply.4000000000.tmp");
    for f in [&stale, &alive, &other] {
        std::fs::write(f, b"partial").unwrap();
    }
    write_shape(&path, &crate::fixtures::tetrahedron()).unwrap();
    if std::path::Path::new("/proc/self").exists() {
        assert!(!stale.exists(), "the dead writer's temporary is removed");
    }
    assert!(alive.exists() && other.exists(), "a live writer's and another file's temporaries stay");
}

#[test]
fn shapes_in_map_coordinates_keep_their_precision_through_every_format() {
    // A body-sized sphere at an offset of 1e7 (UTM-like), positions known in f64.
    let sphere = crate::fixtures::icosphere(2);
    let offset = [1.0e7, 120.0, 5.0e6];
    let positions: Vec<[f64; 3]> = sphere.points.iter().map(|p| [0, 1, 2].map(|c| offset[c] + 0.9 * p[c] as f64)).collect();
    let mut mesh = Mesh::from_positions(&positions);
    mesh.faces = sphere.faces.clone();
    assert!(mesh.has_origin());
    for format in [Format::Ply, Format::Obj, Format::Off, Format::Xyz, Format::Csv, Format::Npy] {
        let p = Path::new("mem");
        let back = parse_shape(&encode_shape(&mesh, format, p).unwrap(), format, p).unwrap();
        let worst = (0..positions.len())
            .map(|i| (0..3).map(|c| (back.position(i)[c] - positions[i][c]).abs()).fold(0.0, f64::max))
            .fold(0.0, f64::max);
        assert!(worst < 1e-6, "{format:?}: {worst} off");
    }
    for encoding in [ply::Encoding::Ascii, ply::Encoding::BinaryBigEndian] {
        let back = ply::parse(&ply::encode(&mesh, encoding), Path::new("mem")).unwrap();
        assert!((back.position(7)[0] - positions[7][0]).abs() < 1e-6, "{encoding:?}");
    }
    // A coordinate given in the file comes back as written.
    let text = b"5000001.313657 120.5 4000002.25\n5000001.9 121.7 4000002.8\n5000000.7 119.1 4000001.2\n";
    let cloud = xyz::parse(text, Path::new("mem")).unwrap();
    let written = String::from_utf8(xyz::encode(&cloud, b' ')).unwrap();
    assert!(written.starts_with("5000001.313657 120.5 4000002.25\n"), "{written}");
    // An exact float64 array at +1e7 keeps its distinct points.
    let npy = npy::encode_mesh(&mesh);
    let back = npy::parse(&npy, Path::new("mem")).unwrap();
    let distinct: std::collections::HashSet<[u32; 3]> = back.points.iter().map(|p| p.map(f32::to_bits)).collect();
    assert_eq!(distinct.len(), sphere.points.len());
    // Shapes near the origin are kept as they are.
    assert!(!Mesh::from_positions(&[[0.1, 1.7, 0.2], [0.3, 0.0, -0.2]]).has_origin());
    assert!(!Mesh::from_positions(&[[900.0, 1700.0, 200.0], [-300.0, 0.0, -200.0]]).has_origin());
}

#[test]
fn glb_round_trips_through_the_gltf_crate() {
    let sphere = crate::fixtures::icosphere(2);
    let n = sphere.points.len();
    let mesh = Mesh {
        colors: Some((0..n).map(|i| [(i % 256) as u8, 7, 200]).collect()),
        uvs: Some((0..n).map(|i| [i as f32 / n as f32, 0.5]).collect()),
        ..sphere.clone()
    };
    let bytes = encode_shape(&mesh, Format::Glb, Path::new("m.glb")).unwrap();
    // The crate's own reader sees one triangle mesh with our positions and indices.
    let gltf = gltf::Gltf::from_slice(&bytes).unwrap();
    let prim = gltf.meshes().next().unwrap().primitives().next().unwrap();
    let reader = prim.reader(|_| gltf.blob.as_deref());
    assert_eq!(reader.read_positions().unwrap().collect::<Vec<_>>(), mesh.points);
    assert_eq!(reader.read_indices().unwrap().into_u32().count(), 3 * mesh.faces.len());
    let normals: Vec<[f32; 3]> = reader.read_normals().unwrap().collect();
    assert!(normals.iter().all(|v| ((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt() - 1.0).abs() < 1e-5));
    // And ours reads back everything it wrote.
    let back = parse_shape(&bytes, Format::Glb, Path::new("m.glb")).unwrap();
    assert_eq!((&back.points, &back.faces, &back.colors, &back.uvs), (&mesh.points, &mesh.faces, &mesh.colors, &mesh.uvs));
    // A cloud is a point primitive; garbage is refused naming the file.
    let cloud = Mesh::from_points(sphere.points.clone());
    let back = roundtrip(&cloud, Format::Glb);
    assert_eq!((back.points.len(), back.faces.len()), (n, 0));
    assert!(err_of(b"glTF\x02\x00\x00\x00garbage", Format::Glb).contains("bad.file"));
}

#[test]
fn region_labels_are_the_trimmed_non_blank_lines() {
    assert_eq!(region_labels("head\n  torso \r\n\nhands\n"), vec!["head", "torso", "hands"]);
    assert!(region_labels("\n \n").is_empty());
}
