//! `report.html` of `eval`, `eval merge` and `compare`: the report's numbers as a
//! [`tm_viz::html::Page`], and the 3D view of a rendered pair (B in reference colours, A and A's
//! registration through the map, A's error heat map).
use std::path::Path;

use tm_eval::pairs::Pair;
use tm_eval::report::{Aggregate, Evaluation, DOUBTFUL_CONFIDENCE};
use tm_geom::Point;
use tm_viz::html::{Cell, Column, Curve, Page, Row, Shape3d, View3d};

use crate::commands::pictures::colors_through;

/// A's colours through the map, and A's error heat map (grey where A has no ground truth).
pub fn pair_colours(pair: &Pair, map: &[usize], errors: &[f32]) -> (Vec<[u8; 3]>, Vec<[u8; 3]>) {
    let pred: Vec<Option<usize>> = map.iter().map(|&j| Some(j)).collect();
    let via_map = colors_through(&pair.b.points, &pred);
    let mut k = 0;
    let heat = pair
        .gt
        .iter()
        .map(|g| {
            if g.is_some() {
                let e = errors[k];
                k += 1;
                tm_viz::colors::error_color(e)
            } else {
                [160, 160, 160]
            }
        })
        .collect();
    (via_map, heat)
}

/// The 3D view of one rendered pair, in the colours [`pair_colours`] gave; `picture` the PNG
/// beside the report.
pub fn pair_view(pair: &Pair, (via_map, heat): (Vec<[u8; 3]>, Vec<[u8; 3]>), registered: &[Point], method: &str, picture: &str) -> View3d {
    let a_faces = pair.a.faces.clone();
    View3d {
        title: format!("pair {}", pair.name),
        picture: Some(picture.to_string()),
        shapes: vec![
            Shape3d {
                label: "A (source) via the map".into(),
                points: pair.a.points.clone(),
                faces: a_faces.clone(),
                colors: via_map.clone(),
            },
            Shape3d { label: format!("A registered by {method}"), points: registered.to_vec(), faces: a_faces.clone(), colors: via_map },
            Shape3d {
                label: "B (target)".into(),
                points: pair.b.points.clone(),
                faces: pair.b.faces.clone(),
                colors: tm_viz::colors::reference_colors(&pair.b.points),
            },
            Shape3d { label: "A's error (0–0.25)".into(), points: pair.a.points.clone(), faces: a_faces, colors: heat },
        ],
    }
}

/// The views of a report folder's pictures alone (`eval merge`, whose shards kept no shapes).
pub fn picture_views(dir: &Path) -> Vec<View3d> {
    let mut names: Vec<String> =
        std::fs::read_dir(dir).map(|d| d.flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect()).unwrap_or_default();
    names.retain(|n| n.starts_with("pair_") && n.ends_with(".png"));
    names.sort();
    names.into_iter().map(|n| View3d { title: format!("pair {}", &n[5..n.len() - 4]), picture: Some(n), shapes: Vec::new() }).collect()
}

fn column((key, label): (&str, &str)) -> Column {
    Column { key: key.to_string(), label: label.to_string() }
}

fn summary(agg: &Aggregate) -> Vec<(String, String)> {
    let mut s = vec![
        ("method".to_string(), agg.method.clone()),
        ("set".to_string(), agg.set.clone()),
        ("pairs".to_string(), agg.pairs.to_string()),
        ("mean geodesic error".to_string(), format!("{:.4}", agg.mean_geodesic_error)),
        ("area-weighted mean geodesic error".to_string(), format!("{:.4}", agg.area_weighted_geodesic_error)),
        ("Chamfer".to_string(), format!("{:.4}", agg.chamfer)),
        ("Max EU / Mean EU".to_string(), format!("{:.4} / {:.4}", agg.max_eu, agg.mean_eu)),
        ("seconds per pair".to_string(), format!("{:.3}", agg.seconds_per_pair)),
    ];
    if agg.refine_steps > 0 {
        s.push(("refinement steps".into(), agg.refine_steps.to_string()));
    }
    if let Some(k) = agg.zoomout {
        s.push(("ZoomOut eigenfunctions".into(), k.to_string()));
    }
    if let Some(shard) = &agg.shard {
        s.push(("shard".into(), shard.clone()));
    }
    for (r, e) in &agg.regions {
        s.push((format!("region {r}"), format!("{e:.4}")));
    }
    if !agg.doubtful.is_empty() {
        s.push((format!("doubtful (confidence below {DOUBTFUL_CONFIDENCE})"), agg.doubtful.join(", ")));
    }
    s
}

/// The page of one evaluation, with `views` of its rendered pairs.
pub fn eval_page(e: &Evaluation, views: Vec<View3d>) -> Page {
    let agg = &e.aggregate;
    let has_confidence = e.rows.iter().any(|r| r.confidence.is_some());
    let has_orientation = e.rows.iter().any(|r| r.orientation.is_some());
    let mut columns: Vec<Column> = [
        ("pair", "pair"),
        ("error", "mean geodesic error"),
        ("area", "area-weighted"),
        ("chamfer", "Chamfer"),
        ("max-eu", "Max EU"),
        ("mean-eu", "Mean EU"),
        ("seconds", "seconds"),
    ]
    .map(column)
    .to_vec();
    if has_confidence {
        columns.push(column(("confidence", "confidence")));
    }
    if has_orientation {
        columns.extend([column(("yaw-a", "A's turn (°)")), column(("yaw-b", "B's turn (°)"))]);
    }
    let rows = e
        .rows
        .iter()
        .map(|r| {
            let mut cells = vec![
                Cell::text(&r.pair),
                Cell::number(r.mean_geodesic_error as f64, 4),
                Cell::number(r.area_weighted_geodesic_error as f64, 4),
                Cell::number(r.chamfer as f64, 4),
                Cell::number(r.max_eu as f64, 4),
                Cell::number(r.mean_eu as f64, 4),
                Cell::number(r.seconds, 3),
            ];
            if has_confidence {
                cells.push(r.confidence.map_or(Cell::text("—"), |c| Cell::number(c as f64, 3)));
            }
            if has_orientation {
                let o = r.orientation.as_ref();
                cells.push(o.map_or(Cell::text("—"), |o| Cell::number(o.a_yaw_deg as f64, 0)));
                cells.push(o.map_or(Cell::text("—"), |o| Cell::number(o.b_yaw_deg as f64, 0)));
            }
            Row { cells, flagged: r.confidence.is_some_and(|c| c < DOUBTFUL_CONFIDENCE) }
        })
        .collect();
    Page {
        title: format!("Evaluation: {} on {}", agg.method, agg.set),
        intro: vec![format!(
            "{} pairs, mean geodesic error {:.4}. Highlighted rows are doubtful pairs (confidence below {DOUBTFUL_CONFIDENCE}). Written by transmatch eval; the numbers are those of metrics.json and pairs.json beside this page.",
            agg.pairs, agg.mean_geodesic_error
        )],
        summary: summary(agg),
        columns,
        rows,
        curves: vec![Curve { label: agg.method.clone(), errors: e.errors.clone() }],
        max_error: 0.25,
        views,
    }
}

/// The page of `compare`: one row per report, one curve each.
pub fn compare_page(reports: &[(String, Aggregate, Vec<f32>)]) -> Page {
    let columns: Vec<Column> = [
        ("report", "report"),
        ("method", "method"),
        ("set", "set"),
        ("pairs", "pairs"),
        ("error", "mean geodesic error"),
        ("area", "area-weighted"),
        ("chamfer", "Chamfer"),
        ("max-eu", "Max EU"),
        ("mean-eu", "Mean EU"),
        ("seconds", "s/pair"),
    ]
    .map(column)
    .to_vec();
    let rows = reports
        .iter()
        .map(|(name, a, _)| Row {
            cells: vec![
                Cell::text(name),
                Cell::text(&a.method),
                Cell::text(&a.set),
                Cell::number(a.pairs as f64, 0),
                Cell::number(a.mean_geodesic_error as f64, 4),
                Cell::number(a.area_weighted_geodesic_error as f64, 4),
                Cell::number(a.chamfer as f64, 4),
                Cell::number(a.max_eu as f64, 4),
                Cell::number(a.mean_eu as f64, 4),
                Cell::number(a.seconds_per_pair, 3),
            ],
            flagged: false,
        })
        .collect();
    Page {
        title: "Comparison".into(),
        intro: vec![format!("{} reports. Written by transmatch compare.", reports.len())],
        summary: Vec::new(),
        columns,
        rows,
        curves: reports.iter().map(|(name, a, e)| Curve { label: format!("{} {name}", a.method), errors: e.clone() }).collect(),
        max_error: 0.25,
        views: Vec::new(),
    }
}
