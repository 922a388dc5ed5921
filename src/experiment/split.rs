//! The three splits of layouts, by name: where a number comes from decides what it may be used for.
//!
//! ```text
//! train       the layouts training episodes meet: drawn from each actor's 64-bit random stream,
//!             never chosen by hand and never evaluated
//! validation  every layout a person looks at to decide something: the old evaluation range
//!             1_000_000 + 1000 seed + i (default of `eval` and `reproduce`), and any seeds given
//!             by hand (`eval --seeds`, `trace --seed`, the 9 000 001+ range of earlier sessions)
//! test        TEST_BASE + 1000 seed + i: evaluated only for a final table
//!             (`reproduce --split test`), never to choose a setting
//! ```
//!
//! The rule (docs/USAGE.md, "Splits"): no setting is chosen by looking at test numbers. A change to the
//! code or a preset made after a test evaluation has been looked at needs a new test range:
//! [`TEST_RANGE`] goes up by one, [`TEST_BASE`] moves to layouts no command has evaluated, and
//! the CHANGELOG says so. Hand-given seeds inside the test range are refused, so the test layouts
//! cannot be evaluated by accident under the validation name.
//!
//! Training layouts come from 64-bit random streams, so with overwhelming probability they meet
//! neither evaluation range.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::{ExpError, Result};

/// Which layouts a number was measured on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Split {
    /// The training episodes' own layouts (random streams); never evaluated.
    Train,
    /// Layouts for every decision (the default; every evaluation before splits existed was one).
    #[default]
    Validation,
    /// Layouts kept for the final tables.
    Test,
}

/// The generation of the test range: goes up by one whenever a change made after a test
/// evaluation retires the range (module docs).
pub const TEST_RANGE: u32 = 1;

/// The first layout seed of the test range [`TEST_RANGE`]. No command evaluated a seed in
/// `[TEST_BASE, TEST_BASE + TEST_SPAN)` before this range was named.
pub const TEST_BASE: u64 = 3_100_000_000;

/// The width of the test range: run seeds `0..TEST_SPAN / 1000`, 1000 episodes each.
pub const TEST_SPAN: u64 = 100_000_000;

/// The first layout seed of the validation split's derived range.
const VALIDATION_BASE: u64 = 1_000_000;

/// Episodes per run seed within either derived range.
const PER_SEED: u64 = 1000;

impl Split {
    /// Every split.
    pub const ALL: [Split; 3] = [Split::Train, Split::Validation, Split::Test];

    /// The config and command-line name (`train`, `validation`, `test`).
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Validation => "validation",
            Split::Test => "test",
        }
    }

    /// The layout seeds of run seed `seed`'s `episodes` evaluation episodes on this split:
    /// `1_000_000 + 1000 seed + i` (validation) or `TEST_BASE + 1000 seed + i` (test). Refused
    /// for `train`, for more than 1000 episodes (the next seed's layouts), and where a validation
    /// seed would fall into the test range or a test seed beyond it.
    pub fn seeds(self, seed: u64, episodes: usize) -> Result<Vec<u64>> {
        let base = match self {
            Split::Train => {
                return Err(ExpError::Usage(
                    "the train split has no evaluation layouts (training draws its own); use validation or test".into(),
                ))
            }
            Split::Validation => VALIDATION_BASE,
            Split::Test => TEST_BASE,
        };
        if episodes as u64 > PER_SEED {
            return Err(ExpError::Usage(format!(
                "at most {PER_SEED} evaluation episodes per run seed (--episodes {episodes}); more would meet the next seed's layouts"
            )));
        }
        let seeds: Option<Vec<u64>> =
            (0..episodes as u64).map(|i| seed.checked_mul(PER_SEED)?.checked_add(base + i)).collect();
        let Some(seeds) = seeds else {
            return Err(ExpError::Usage(format!("run seed {seed} is too large for derived layout seeds")));
        };
        if self == Split::Test && seeds.iter().any(|&s| !in_test_range(s)) {
            return Err(ExpError::Usage(format!(
                "run seed {seed} has no test layouts: the test range holds run seeds 0 to {}",
                TEST_SPAN / PER_SEED - 1
            )));
        }
        if self == Split::Validation {
            check_hand_seeds(&seeds)?;
        }
        Ok(seeds)
    }

    /// How the split's layouts are chosen, for reports: one sentence.
    pub fn describe(self) -> String {
        match self {
            Split::Train => "the training episodes' own layouts".to_owned(),
            Split::Validation => format!(
                "validation layouts (seeds {VALIDATION_BASE} + 1000 seed + i): the split every setting may be chosen on"
            ),
            Split::Test => format!(
                "test layouts of test range {TEST_RANGE} (seeds {TEST_BASE} + 1000 seed + i): kept for final tables, never used to choose a setting"
            ),
        }
    }
}

/// Whether `seed` lies in the test range.
pub fn in_test_range(seed: u64) -> bool {
    (TEST_BASE..TEST_BASE + TEST_SPAN).contains(&seed)
}

/// Refuses layout seeds given by hand (validation) that lie in the test range.
pub fn check_hand_seeds(seeds: &[u64]) -> Result<()> {
    match seeds.iter().find(|&&s| in_test_range(s)) {
        Some(s) => Err(ExpError::Usage(format!(
            "layout seed {s} lies in the test range ({TEST_BASE} to {}), which only `--split test` evaluates",
            TEST_BASE + TEST_SPAN - 1
        ))),
        None => Ok(()),
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Split {
    type Err = ExpError;

    fn from_str(s: &str) -> Result<Self> {
        Split::ALL.into_iter().find(|p| p.name() == s).ok_or_else(|| ExpError::Unknown {
            what: "split",
            name: s.into(),
            expected: "validation, test".into(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_validation_split_keeps_the_old_evaluation_layouts() {
        // Every evaluation before the splits used 1_000_000 + 1000 seed + i; they are validation.
        assert_eq!(Split::Validation.seeds(2, 3).unwrap(), vec![1_002_000, 1_002_001, 1_002_002]);
        assert_ne!(Split::Validation.seeds(1, 3).unwrap(), Split::Validation.seeds(2, 3).unwrap());
    }

    #[test]
    fn test_layouts_are_disjoint_from_validation_and_from_hand_seeds() {
        let test = Split::Test.seeds(3, 20).unwrap();
        assert_eq!(test[0], TEST_BASE + 3000);
        assert!(test.iter().all(|&s| in_test_range(s)));
        for seed in [1, 2, 3, 5, 99_999] {
            let v = Split::Validation.seeds(seed, 1000).unwrap();
            assert!(v.iter().all(|&s| !in_test_range(s)), "seed {seed}");
            let t = Split::Test.seeds(seed, 1000).unwrap();
            assert!(t.iter().all(|s| !v.contains(s)));
        }
        // The 9 000 001+ range of earlier sessions is validation, and a test seed given by hand is refused.
        assert!(check_hand_seeds(&[9_000_001, 9_000_020]).is_ok());
        let err = check_hand_seeds(&[9_000_001, test[4]]).unwrap_err().to_string();
        assert!(err.contains(&test[4].to_string()) && err.contains("--split test"), "{err}");
        // A validation run seed whose layouts would reach the test range is refused, not mislabelled.
        assert!(Split::Validation.seeds((TEST_BASE - VALIDATION_BASE) / 1000, 1).is_err());
    }

    #[test]
    fn bad_requests_are_refused_with_a_message() {
        assert!(Split::Train.seeds(1, 10).unwrap_err().to_string().contains("train split"));
        assert!(Split::Test.seeds(1, 1001).unwrap_err().to_string().contains("at most 1000"));
        assert!(Split::Test.seeds(TEST_SPAN / 1000, 1).unwrap_err().to_string().contains("no test layouts"));
        assert!(Split::Test.seeds(u64::MAX, 1).is_err());
        assert!(Split::Validation.seeds(u64::MAX / 10, 1).unwrap_err().to_string().contains("too large"));
        assert_eq!("test".parse::<Split>().unwrap(), Split::Test);
        assert!("holdout".parse::<Split>().unwrap_err().to_string().contains("validation, test"));
        for s in Split::ALL {
            assert_eq!(s.name().parse::<Split>().unwrap(), s);
            assert_eq!(serde_json::to_string(&s).unwrap(), format!("\"{}\"", s.name()));
        }
    }
}
