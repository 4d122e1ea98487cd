//! `--shard I/N | auto | auto/N`, shared by `batch`, `eval` and `data generate`: one process's
//! share of a run spread over a cluster (docs/cluster.md).
use tm_geom::shard::Shard;

/// Slurm job arrays: this task's id, and the array's count or bounds.
const SLURM_ID: &str = "SLURM_ARRAY_TASK_ID";
const SLURM_COUNT: &str = "SLURM_ARRAY_TASK_COUNT";
const SLURM_MIN: &str = "SLURM_ARRAY_TASK_MIN";
const SLURM_MAX: &str = "SLURM_ARRAY_TASK_MAX";
/// Kubernetes Indexed Jobs: this pod's index (the count is the job's `completions`, given).
const K8S_INDEX: &str = "JOB_COMPLETION_INDEX";

/// What the user wrote after `--shard`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShardSpec {
    /// `I/N`: shard I (0-based) of N.
    Fixed(Shard),
    /// `auto` (Slurm array) or `auto/N` (index from the scheduler, N shards).
    Auto(Option<usize>),
}

/// The `--shard` option.
#[derive(clap::Args, Debug, Clone, Copy, Default)]
pub struct ShardArgs {
    /// Take only shard I of N of the items (0-based, item k goes to shard k mod N); `auto` reads a
    /// Slurm array task's index and count, `auto/N` the index of a Slurm array task or of a
    /// Kubernetes Indexed Job pod (JOB_COMPLETION_INDEX) with N shards.
    #[arg(long, value_name = "I/N|auto", value_parser = parse_shard)]
    pub shard: Option<ShardSpec>,
}

impl ShardArgs {
    /// The shard this process runs (the whole run without `--shard`).
    ///
    /// # Errors
    /// `auto` outside a scheduler that says which task this is, or inconsistent variables.
    pub fn resolve(&self) -> anyhow::Result<Shard> {
        let env = |name: &str| std::env::var(name).ok();
        match self.shard {
            None => Ok(Shard::ALL),
            Some(ShardSpec::Fixed(s)) => Ok(s),
            Some(ShardSpec::Auto(count)) => from_env(count, &env).map_err(|e| anyhow::anyhow!("--shard auto: {e}")),
        }
    }
}

fn parse_shard(text: &str) -> Result<ShardSpec, String> {
    let number = |t: &str| t.trim().parse::<usize>().map_err(|_| format!("`{t}` is not a whole number (expected I/N, auto or auto/N)"));
    match text.split_once('/') {
        None if text == "auto" => Ok(ShardSpec::Auto(None)),
        Some(("auto", n)) => {
            let n = number(n)?;
            Shard::new(0, n)?;
            Ok(ShardSpec::Auto(Some(n)))
        }
        Some((i, n)) => Ok(ShardSpec::Fixed(Shard::new(number(i)?, number(n)?)?)),
        None => Err(format!("`{text}`: expected I/N (e.g. 0/4), auto or auto/N")),
    }
}

/// The shard a scheduler's environment names: Slurm's array variables (the id counted from the
/// array's first index), else Kubernetes' completion index with the count given.
fn from_env(count: Option<usize>, env: &dyn Fn(&str) -> Option<String>) -> Result<Shard, String> {
    let number = |name: &str| -> Result<Option<usize>, String> {
        env(name).map(|v| v.trim().parse::<usize>().map_err(|_| format!("{name}={v:?} is not a whole number"))).transpose()
    };
    if let Some(id) = number(SLURM_ID)? {
        let min = number(SLURM_MIN)?.unwrap_or(0);
        let offset = id.checked_sub(min).ok_or(format!("{SLURM_ID}={id} is below {SLURM_MIN}={min}"))?;
        let (slurm_count, max) = (number(SLURM_COUNT)?, number(SLURM_MAX)?);
        if let Some(max) = max {
            if id > max {
                return Err(format!("{SLURM_ID}={id} is above {SLURM_MAX}={max}: the scheduler's variables disagree"));
            }
        }
        // The array's step (`--array=0-15:4` has ids 0, 4, 8, 12): from MIN, MAX and COUNT.
        let (index, slurm_count) = match (slurm_count, max) {
            (Some(c), Some(max)) => {
                let span = max - min;
                let step = match c {
                    0 => return Err(format!("{SLURM_COUNT}=0: an array has at least one task")),
                    1 if span == 0 => 1,
                    1 => {
                        return Err(format!(
                            "{SLURM_COUNT}=1 but {SLURM_MIN}={min} and {SLURM_MAX}={max}: the scheduler's variables disagree"
                        ))
                    }
                    _ if span % (c - 1) != 0 || span == 0 => {
                        return Err(format!(
                            "{SLURM_COUNT}={c} does not fit {SLURM_MIN}={min} and {SLURM_MAX}={max}: the scheduler's variables disagree"
                        ))
                    }
                    _ => span / (c - 1),
                };
                if offset % step != 0 {
                    return Err(format!("{SLURM_ID}={id} is not one of the array's ids ({min} to {max} by {step})"));
                }
                (offset / step, Some(c))
            }
            (Some(c), None) => (offset, Some(c)),
            (None, Some(max)) => (offset, Some(max + 1 - min)),
            (None, None) => (offset, None),
        };
        let count = count
            .or(slurm_count)
            .ok_or(format!("{SLURM_ID} is set but neither {SLURM_COUNT} nor {SLURM_MAX}: give the count, --shard auto/N"))?;
        return Shard::new(index, count);
    }
    if let Some(index) = number(K8S_INDEX)? {
        let count = count.ok_or(format!("{K8S_INDEX} gives the index only: give the count, --shard auto/N"))?;
        return Shard::new(index, count);
    }
    Err(format!("neither {SLURM_ID} (Slurm job array) nor {K8S_INDEX} (Kubernetes Indexed Job) is set; give --shard I/N"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env_of<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |name| vars.iter().find(|(k, _)| *k == name).map(|(_, v)| v.to_string())
    }

    #[test]
    fn parses_fixed_and_auto_shards() {
        assert_eq!(parse_shard("2/4"), Ok(ShardSpec::Fixed(Shard { index: 2, count: 4 })));
        assert_eq!(parse_shard("auto"), Ok(ShardSpec::Auto(None)));
        assert_eq!(parse_shard("auto/8"), Ok(ShardSpec::Auto(Some(8))));
        for bad in ["4/4", "1/0", "x/2", "3", "auto/0", "-1/2"] {
            assert!(parse_shard(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn reads_slurm_arrays_and_kubernetes_indexed_jobs() {
        // `sbatch --array=0-3`: ids 0..3, count 4.
        let slurm = [(SLURM_ID, "2"), (SLURM_COUNT, "4"), (SLURM_MIN, "0"), (SLURM_MAX, "3")];
        assert_eq!(from_env(None, &env_of(&slurm)), Ok(Shard { index: 2, count: 4 }));
        // `--array=1-4` without COUNT (older Slurm): counted from MIN.
        let one_based = [(SLURM_ID, "1"), (SLURM_MIN, "1"), (SLURM_MAX, "4")];
        assert_eq!(from_env(None, &env_of(&one_based)), Ok(Shard { index: 0, count: 4 }));
        let k8s = [(K8S_INDEX, "3")];
        assert_eq!(from_env(Some(5), &env_of(&k8s)), Ok(Shard { index: 3, count: 5 }));
        assert!(from_env(None, &env_of(&k8s)).unwrap_err().contains("auto/N"));
        assert!(from_env(None, &env_of(&[])).unwrap_err().contains("--shard I/N"));
        assert!(from_env(Some(2), &env_of(&[(K8S_INDEX, "2")])).is_err(), "index outside the count");
        assert!(from_env(None, &env_of(&[(SLURM_ID, "x"), (SLURM_COUNT, "2")])).unwrap_err().contains("not a whole number"));
        // Variables that disagree are refused, never read as one task running the whole list.
        let inverted = [(SLURM_ID, "5"), (SLURM_MIN, "5"), (SLURM_MAX, "2")];
        assert!(from_env(None, &env_of(&inverted)).unwrap_err().contains("disagree"));
        let wrong_count = [(SLURM_ID, "1"), (SLURM_COUNT, "3"), (SLURM_MIN, "0"), (SLURM_MAX, "3")];
        assert!(from_env(None, &env_of(&wrong_count)).unwrap_err().contains("disagree"));
        // A stepped array, `--array=0-15:4`: ids 0, 4, 8, 12 are shards 0..3.
        let stepped = [(SLURM_ID, "8"), (SLURM_COUNT, "4"), (SLURM_MIN, "0"), (SLURM_MAX, "12")];
        assert_eq!(from_env(None, &env_of(&stepped)), Ok(Shard { index: 2, count: 4 }));
        let off_step = [(SLURM_ID, "6"), (SLURM_COUNT, "4"), (SLURM_MIN, "0"), (SLURM_MAX, "12")];
        assert!(from_env(None, &env_of(&off_step)).unwrap_err().contains("not one of"));
        let single = [(SLURM_ID, "7"), (SLURM_COUNT, "1"), (SLURM_MIN, "7"), (SLURM_MAX, "7")];
        assert_eq!(from_env(None, &env_of(&single)), Ok(Shard { index: 0, count: 1 }));
    }
}
