//! Shards: a deterministic, even share of the units for each of N workers (a Slurm array
//! task, or `--shard I/N`). Unit j of the id-sorted list goes to shard j mod N, so shard
//! sizes differ by at most one and neighbouring (similar-cost) units spread over workers.

use crate::{Error, Result};

/// Shard `index` of `count`, 0-based.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// Parses `I/N` as given to `--shard`.
    pub fn parse(text: &str) -> Result<Shard> {
        let bad = |why: &str| Error::config("--shard", text, why.to_string());
        let (i, n) = text
            .split_once('/')
            .ok_or_else(|| bad("write I/N, e.g. 0/4"))?;
        let index: usize = i.trim().parse().map_err(|_| bad("I is not a number"))?;
        let count: usize = n.trim().parse().map_err(|_| bad("N is not a number"))?;
        Shard::new(index, count).map_err(|_| bad("need 0 ≤ I < N"))
    }

    pub fn new(index: usize, count: usize) -> Result<Shard> {
        if count == 0 || index >= count {
            return Err(Error::config(
                "shard",
                format!("{index}/{count}"),
                "need 0 ≤ I < N",
            ));
        }
        Ok(Shard { index, count })
    }

    /// The shard of a Slurm array task: `SLURM_ARRAY_TASK_ID` with `SLURM_ARRAY_TASK_COUNT`,
    /// or with `SLURM_ARRAY_TASK_MIN` and `_MAX`. `None` outside an array job.
    pub fn from_env(get: impl Fn(&str) -> Option<String>) -> Result<Option<Shard>> {
        let Some(id) = get("SLURM_ARRAY_TASK_ID") else {
            return Ok(None);
        };
        let num = |name: &str, v: &str| {
            v.trim()
                .parse::<usize>()
                .map_err(|_| Error::config(name, v, "not a whole number"))
        };
        let id = num("SLURM_ARRAY_TASK_ID", &id)?;
        let (min, count) = match (
            get("SLURM_ARRAY_TASK_COUNT"),
            get("SLURM_ARRAY_TASK_MIN"),
            get("SLURM_ARRAY_TASK_MAX"),
        ) {
            (Some(c), min, _) => (
                min.map(|m| num("SLURM_ARRAY_TASK_MIN", &m))
                    .transpose()?
                    .unwrap_or(0),
                num("SLURM_ARRAY_TASK_COUNT", &c)?,
            ),
            (None, Some(min), Some(max)) => {
                let (min, max) = (
                    num("SLURM_ARRAY_TASK_MIN", &min)?,
                    num("SLURM_ARRAY_TASK_MAX", &max)?,
                );
                (min, (max + 1).saturating_sub(min))
            }
            _ => {
                return Err(Error::config(
                    "SLURM_ARRAY_TASK_ID",
                    id,
                    "is set without SLURM_ARRAY_TASK_COUNT or SLURM_ARRAY_TASK_MIN/_MAX",
                ))
            }
        };
        let index = id.checked_sub(min).ok_or_else(|| {
            Error::config(
                "SLURM_ARRAY_TASK_ID",
                id,
                format!("is below SLURM_ARRAY_TASK_MIN {min}"),
            )
        })?;
        Shard::new(index, count).map(Some)
    }

    /// Whether unit `j` (of the id-sorted list) is this shard's.
    pub fn owns(&self, j: usize) -> bool {
        j % self.count == self.index
    }

    /// This shard's share of `items`, in order.
    pub fn select<T: Clone>(&self, items: &[T]) -> Vec<T> {
        items
            .iter()
            .enumerate()
            .filter(|(j, _)| self.owns(*j))
            .map(|(_, t)| t.clone())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_evenly() {
        let items: Vec<usize> = (0..23).collect();
        for n in [1, 2, 3, 7] {
            let parts: Vec<Vec<usize>> = (0..n)
                .map(|i| Shard::new(i, n).unwrap().select(&items))
                .collect();
            let mut all: Vec<usize> = parts.concat();
            all.sort();
            assert_eq!(all, items);
            let (lo, hi) = (
                parts.iter().map(Vec::len).min().unwrap(),
                parts.iter().map(Vec::len).max().unwrap(),
            );
            assert!(hi - lo <= 1, "n={n}: {lo}..{hi}");
        }
    }

    #[test]
    fn env_count_or_min_max() {
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |k: &str| {
                pairs
                    .iter()
                    .find(|(n, _)| *n == k)
                    .map(|(_, v)| v.to_string())
            }
        };
        assert_eq!(Shard::from_env(env(&[])).unwrap(), None);
        assert_eq!(
            Shard::from_env(env(&[
                ("SLURM_ARRAY_TASK_ID", "2"),
                ("SLURM_ARRAY_TASK_COUNT", "4")
            ]))
            .unwrap(),
            Some(Shard { index: 2, count: 4 })
        );
        assert_eq!(
            Shard::from_env(env(&[
                ("SLURM_ARRAY_TASK_ID", "5"),
                ("SLURM_ARRAY_TASK_MIN", "3"),
                ("SLURM_ARRAY_TASK_MAX", "6")
            ]))
            .unwrap(),
            Some(Shard { index: 2, count: 4 })
        );
        assert!(Shard::parse("3/3").is_err());
        assert_eq!(Shard::parse("1/3").unwrap(), Shard { index: 1, count: 3 });
    }
}
