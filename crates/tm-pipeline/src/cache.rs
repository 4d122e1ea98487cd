//! The target cache of a [`crate::Registrar`]: a target met by several sources is fitted,
//! area-estimated and encoded once.
use burn::prelude::*;
use tm_geom::frame::Frame;
use tm_geom::Point;

/// Targets whose frame, areas and latents a [`Registrar`] keeps, most recent first.
pub const TARGET_CACHE_SIZE: usize = 4;

/// What a target costs to prepare, kept for the next source that meets it: its frame and area
/// estimate (keyed by its raw points, in order) and its latents (keyed by its model-frame points
/// and areas, in any order: the encoder does not see the order, so a shuffled copy hits too).
#[derive(Default)]
pub(crate) struct TargetCache {
    pub fits: std::collections::VecDeque<(u64, (Frame, Vec<f32>))>,
    pub latents: std::collections::VecDeque<(u64, Tensor<3>)>,
    /// Orientations found for shapes (keyed by raw points, up axis and search kind).
    pub orientations: std::collections::VecDeque<(u64, crate::orient::Oriented)>,
    pub hits: usize,
}

impl TargetCache {
    /// The orientation cached under `key` (counted as a hit), if any.
    pub fn orientation(&mut self, key: u64) -> Option<crate::orient::Oriented> {
        let found = self.orientations.iter().find(|(k, _)| *k == key).map(|(_, o)| *o);
        self.hits += found.is_some() as usize;
        found
    }
}

/// A hash of a point sequence.
pub(crate) fn sequence_key(points: &[Point]) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    for p in points {
        p.map(f32::to_bits).hash(&mut h);
    }
    h.finish()
}

/// An order-independent hash of points (and optional per-point values): the wrapping sum of
/// each point's own hash, with the count.
pub(crate) fn cloud_key(points: &[Point], values: Option<&[f32]>) -> u64 {
    use std::hash::{Hash, Hasher};
    let sum = points.iter().enumerate().fold(0u64, |acc, (i, p)| {
        let mut h = std::collections::hash_map::DefaultHasher::new();
        p.map(f32::to_bits).hash(&mut h);
        values.map(|v| v[i].to_bits()).hash(&mut h);
        acc.wrapping_add(h.finish())
    });
    sum ^ (points.len() as u64).rotate_left(32)
}

/// The entry under `key`, moved to the front, or `make()`'s value stored there.
pub(crate) fn cached<T: Clone, E>(
    list: &mut std::collections::VecDeque<(u64, T)>,
    key: u64,
    hits: &mut usize,
    make: impl FnOnce() -> Result<T, E>,
) -> Result<T, E> {
    if let Some(pos) = list.iter().position(|(k, _)| *k == key) {
        *hits += 1;
        let entry = list.remove(pos).expect("position is in range");
        list.push_front(entry.clone());
        return Ok(entry.1);
    }
    let value = make()?;
    list.push_front((key, value.clone()));
    list.truncate(TARGET_CACHE_SIZE);
    Ok(value)
}
