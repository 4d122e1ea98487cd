use tm_data::{body::BodyModel, pose::PoseParams, shape::ShapeParams};
fn main() {
    let dir = std::path::PathBuf::from(std::env::args().nth(1).unwrap());
    if tm_data::assets::verify(&dir).is_err() { tm_data::assets::extract_wheel(std::path::Path::new("/tmp/anny/anny-0.6.2-py3-none-any.whl"), &dir, &mut |s| println!("{s}")).unwrap(); }
    let t = std::time::Instant::now();
    let m = BodyModel::load(std::path::Path::new(&std::env::args().nth(1).unwrap())).unwrap();
    println!("load {:?} bones {} sample {} faces {} mirror {}", t.elapsed(), m.bones.len(), m.sample_ids.len(), m.faces.len(), m.mirror.is_some());
    let s = ShapeParams::default();
    let rest = m.rest_vertices(&s).unwrap();
    let body: Vec<_> = m.output_map.iter().map(|&i| rest[i as usize]).collect();
    let zs: Vec<f64> = rest[..13380].iter().map(|v| v[2]).collect();
    println!("v0 base {:?} notoes {:?}", rest[0], body[0]);
    println!("stature {} minz {}", zs.iter().cloned().fold(f64::MIN, f64::max) - zs.iter().cloned().fold(f64::MAX, f64::min), zs.iter().cloned().fold(f64::MAX, f64::min));
    let (h, r) = m.rest_frames(&rest);
    let b = m.bone("upperleg01.L").unwrap();
    println!("upperleg01.L head {:?} frame {:?}", h[b], r[b]);
    check_posed(&m);
}
fn _unused() {}
pub fn check_posed(m: &BodyModel) {
    use tm_data::body::PoseAngles;
    let tpose: serde_json::Value = serde_json::from_slice(&std::fs::read("/tmp/anny/cache/data/mpfb2/poses/default_fk/t-pose.json").unwrap()).unwrap();
    let mut euler = vec![[0.0; 3]; m.bones.len()];
    for (k, v) in tpose["bone_rotations"].as_object().unwrap() {
        if let Some(i) = m.bone(k) { let a: Vec<f64> = v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect(); euler[i] = [a[0], a[1], a[2]]; }
    }
    let b = m.generate(&ShapeParams::default(), &PoseAngles { euler, root: tm_data::linalg::I3 }).unwrap();
    let o = b.vertices[m.output_map.iter().position(|&x| x == 8787).expect("8787 in notoes")];
    println!("tpose v8787 B = ({:.5}, {:.5}, {:.5})  expect (0.83318, -0.04358, 0.49240)", o[0], -o[2], o[1]);
    let s = ShapeParams { gender: 1.0, age: 0.846, muscle: 0.7, weight: 0.3, height: 0.4, proportions: 0.8, race: [0.0, 0.0, 1.0], local: vec![] };
    let rest = m.rest_vertices(&s).unwrap();
    let zs: Vec<f64> = rest[..13380].iter().map(|v| v[2]).collect();
    println!("targets {} stature {:.5} (1.65394) v100 {:?} (-0.01740, -0.13585, 0.72346)", s.target_weights().len(), zs.iter().cloned().fold(f64::MIN, f64::max) - zs.iter().cloned().fold(f64::MAX, f64::min), m.output_map.iter().position(|&x| x == 100).map(|_| rest[100]));
    let mut euler = vec![[0.0; 3]; m.bones.len()];
    euler[m.bone("upperleg01.L").unwrap()] = [-1.0, 0.1, -0.2];
    euler[m.bone("lowerleg01.L").unwrap()] = [1.2, 0.0, 0.0];
    euler[m.bone("spine03").unwrap()] = [0.2, 0.1, -0.1];
    euler[m.bone("upperarm01.R").unwrap()] = [0.5, -0.2, -1.0];
    let b = m.generate(&s, &PoseAngles { euler, root: tm_data::linalg::rz(0.5) }).unwrap();
    for (i, e) in [(100usize, "(0.18867, -0.17168, 0.67914)")] {
        let o = b.vertices[m.output_map.iter().position(|&x| x as usize == i).expect("in notoes")];
        println!("posed v{i} B = ({:.5}, {:.5}, {:.5}) expect {e}", o[0], -o[2], o[1]);
    }
    let t = std::time::Instant::now();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1);
    for _ in 0..50 { let s = ShapeParams::random_adult(&mut rng); let p = PoseParams::sample_mixture(3.14, &mut rng); m.generate(&s, &p.angles(m)).unwrap(); }
    println!("50 random bodies {:?}", t.elapsed());
}
