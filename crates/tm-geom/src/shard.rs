//! Sharded runs: which items of a numbered list one of several processes takes.
use std::fmt;

/// Shard `index` of `count` (0-based): item `i` of a list belongs to it when
/// `i mod count = index`, so the shards of a run take every item exactly once and each about as
/// many.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// This process's shard, `0..count`.
    pub index: usize,
    /// Shards in the run.
    pub count: usize,
}

impl Default for Shard {
    fn default() -> Self {
        Shard::ALL
    }
}

impl Shard {
    /// The whole list, one process.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Shard `index` of `count`.
    ///
    /// # Errors
    /// A count of 0 or an index not below the count, as a sentence.
    pub fn new(index: usize, count: usize) -> Result<Shard, String> {
        if count == 0 {
            return Err("a run needs at least 1 shard".into());
        }
        if index >= count {
            return Err(format!("shard {index} of {count}: shards are numbered 0 to {}", count - 1));
        }
        Ok(Shard { index, count })
    }

    /// Whether item `item` of the list is this shard's.
    pub fn takes(&self, item: usize) -> bool {
        item % self.count == self.index
    }
}

impl std::str::FromStr for Shard {
    type Err = String;
    /// `I/N`, as [`fmt::Display`] writes it.
    fn from_str(s: &str) -> Result<Shard, String> {
        let (i, n) = s.split_once('/').ok_or_else(|| format!("{s:?} is not I/N"))?;
        let num = |t: &str| t.trim().parse::<usize>().map_err(|_| format!("{s:?} is not I/N"));
        Shard::new(num(i)?, num(n)?)
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_take_every_item_once() {
        let n = 103;
        let shards: Vec<Shard> = (0..4).map(|i| Shard::new(i, 4).unwrap()).collect();
        for item in 0..n {
            assert_eq!(shards.iter().filter(|s| s.takes(item)).count(), 1, "item {item}");
        }
        let sizes: Vec<usize> = shards.iter().map(|s| (0..n).filter(|&i| s.takes(i)).count()).collect();
        assert_eq!(sizes, vec![26, 26, 26, 25]);
        assert!(Shard::new(4, 4).is_err());
        assert!(Shard::new(0, 0).is_err());
        assert!((0..n).all(|i| Shard::ALL.takes(i)));
    }
}
