//! Splitting per-sequence work over independent jobs: shard `I` of `N` takes the sequences whose position in
//! the dataset's sorted sequence list is `I` modulo `N`.
//!
//! A shard writes only per-sequence artefacts into the shared run folder (each sequence's
//! `RUN/reconstruction/SSSS/`), so `N` shard jobs of a batch scheduler (a Slurm job array, a Kubernetes indexed
//! Job) can run at once on different machines over one shared folder; one unsharded call afterwards finds
//! them cached and does the work that needs every sequence. The position counts every sequence of the dataset
//! (validation sequences included, which a stage may then skip), so the split is the same for every stage and
//! for `ba2det-cli reconstruct`.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// Shard `index` of `count` (0-based index; written `I/N` on the command line).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// Which shard, `0 ≤ index < count`.
    pub index: usize,
    /// How many shards there are, ≥ 1.
    pub count: usize,
}

impl Shard {
    /// Shard `index` of `count`.
    ///
    /// # Errors
    /// A message when `count` is 0 or `index ≥ count`.
    pub fn new(index: usize, count: usize) -> Result<Self, String> {
        if count == 0 || index >= count {
            return Err(format!("shard {index}/{count}: needs N ≥ 1 and 0 ≤ I < N"));
        }
        Ok(Self { index, count })
    }

    /// Whether the sequence at `position` of the dataset's sorted sequence list belongs to this shard.
    pub fn owns(&self, position: usize) -> bool {
        position % self.count == self.index
    }

    /// The items of `items` (in dataset order) that belong to this shard.
    pub fn select<T: Clone>(&self, items: &[T]) -> Vec<T> {
        items
            .iter()
            .enumerate()
            .filter(|(i, _)| self.owns(*i))
            .map(|(_, t)| t.clone())
            .collect()
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl FromStr for Shard {
    type Err = String;

    /// Parses `I/N` (`0/4` … `3/4`).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("{s:?} is not a shard I/N (e.g. 0/4)"))?;
        let parse = |t: &str| {
            t.trim()
                .parse::<usize>()
                .map_err(|_| format!("{s:?} is not a shard I/N: {t:?} is not a number"))
        };
        Self::new(parse(i)?, parse(n)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_sequences_by_position_modulo_n() {
        let names: Vec<usize> = (0..7).collect();
        let shards: Vec<Shard> = (0..3).map(|i| Shard::new(i, 3).unwrap()).collect();
        let parts: Vec<Vec<usize>> = shards.iter().map(|s| s.select(&names)).collect();
        assert_eq!(parts, vec![vec![0, 3, 6], vec![1, 4], vec![2, 5]]);
        assert_eq!("2/3".parse::<Shard>().unwrap(), shards[2]);
        assert_eq!(shards[1].to_string(), "1/3");
    }

    #[test]
    fn bad_shards_are_refused_with_the_text() {
        for bad in ["3/3", "1/0", "1", "a/2", "-1/2"] {
            let err = bad.parse::<Shard>().unwrap_err();
            assert!(err.contains(bad) || err.contains("needs N"), "{bad}: {err}");
        }
    }
}
