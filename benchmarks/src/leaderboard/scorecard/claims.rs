//! The paper's claims the scorecard checks, one table ([`CLAIMS`]), and the written rules
//! ([`Rule`]) that judge a measured value against each (`docs/scorecard.md` gives the reason
//! for every bound).

use serde::{Deserialize, Serialize};

/// Whether a claim holds on a row, by its [`Rule`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Verdict {
    /// The measure is within the claim's bound.
    #[serde(rename = "holds")]
    Holds,
    /// Within the looser bound (or the sign without the interval), not the claim's.
    #[serde(rename = "partly")]
    Partly,
    /// Outside both.
    #[serde(rename = "does not hold")]
    DoesNotHold,
}

impl Verdict {
    /// `holds`, `partly`, `does not hold`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Holds => "holds",
            Self::Partly => "partly",
            Self::DoesNotHold => "does not hold",
        }
    }
}

/// How a claim's verdict follows from its measure (bounds inclusive). Written out in
/// `docs/scorecard.md`; [`Rule::verdict`] is the one copy of the rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rule {
    /// `holds` when the value is at most `holds`, `partly` when at most `partly`.
    AtMost {
        /// The claim's bound.
        holds: f64,
        /// The looser bound.
        partly: f64,
    },
    /// `holds` when the value is in `holds`, `partly` when in `partly` (both inclusive).
    Within {
        /// The claim's range.
        holds: (f64, f64),
        /// The looser range.
        partly: (f64, f64),
    },
    /// A falling curve's τ: `holds` when at most `holds`, `partly` when below zero.
    Falls {
        /// The claim's bound.
        holds: f64,
    },
    /// A sign: `holds` when the whole interval is below zero, `partly` when the value is below
    /// zero but the interval reaches zero (or there is none), `does not hold` otherwise.
    Negative,
    /// Not a claim of the paper (our stricter numbers): no verdict.
    Ours,
}

impl Rule {
    /// The verdict on a value and its interval; `None` for [`Rule::Ours`] and undefined values
    /// (NaN).
    pub fn verdict(self, value: f64, ci_high: Option<f64>) -> Option<Verdict> {
        if !value.is_finite() {
            return None;
        }
        let pick = |holds: bool, partly: bool| {
            Some(if holds {
                Verdict::Holds
            } else if partly {
                Verdict::Partly
            } else {
                Verdict::DoesNotHold
            })
        };
        match self {
            Self::AtMost { holds, partly } => pick(value <= holds, value <= partly),
            Self::Within { holds, partly } => pick(
                (holds.0..=holds.1).contains(&value),
                (partly.0..=partly.1).contains(&value),
            ),
            Self::Falls { holds } => pick(value <= holds, value < 0.0),
            Self::Negative => pick(value < 0.0 && ci_high.is_some_and(|h| h < 0.0), value < 0.0),
            Self::Ours => None,
        }
    }
}

/// One claim: what is measured, where the paper says it, and how it is judged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Claim {
    /// Machine name (`counting-bias`).
    pub id: &'static str,
    /// The claim in our words.
    pub claim: &'static str,
    /// Where the paper makes it.
    pub section: &'static str,
    /// The measure's name (defined in `docs/scorecard.md`).
    pub measure: &'static str,
    /// The paper's own statement.
    pub paper: &'static str,
    /// The verdict's rule.
    pub rule: Rule,
}

const COUNTING: &str = "IV-A (cleaning and spreading), fig. 9";
const POURING: &str = "IV-B (pouring), fig. 12";
const DISTANCE: &str = "IV-A, fig. 10";
const OURS: &str = "ours (not in the paper)";

/// Every claim the scorecard checks, in the order rows are written.
pub const CLAIMS: [Claim; 15] = [
    Claim {
        id: "counting-bias",
        claim: "the final count error is nearly zero at every goal",
        section: COUNTING,
        measure: "max_goal_abs_mean_error",
        paper: "the error is reasonably constant and nearly zero throughout the range of goal objects",
        rule: Rule::AtMost {
            holds: 1.0,
            partly: 2.0,
        },
    },
    Claim {
        id: "counting-spread-peak",
        claim: "the spread is widest in clutter, at 10-13 objects",
        section: COUNTING,
        measure: "spread_peak_goal",
        paper: "the precision is worse when the clutter is large (10 < n_goal < 13)",
        rule: Rule::Within {
            holds: (10.0, 13.0),
            partly: (8.0, 15.0),
        },
    },
    Claim {
        id: "pouring-bias",
        claim: "the mean pouring error is within one pour at every level",
        section: POURING,
        measure: "max_level_abs_mean_error",
        paper: "mean and two standard deviations from 20 trials per level (the figure's means lie within about one pour)",
        rule: Rule::AtMost {
            holds: 15.0,
            partly: 30.0,
        },
    },
    Claim {
        id: "pouring-spread",
        claim: "the spread is about the same at every level but the empty cup",
        section: POURING,
        measure: "spread_ratio",
        paper: "apart from the case where the goal is to empty the cup, the variance is roughly similar",
        rule: Rule::AtMost {
            holds: 2.0,
            partly: 3.0,
        },
    },
    Claim {
        id: "pouring-under-pour",
        claim: "the robot under-pours at high levels (60 % of full and above)",
        section: POURING,
        measure: "high_level_mean_error",
        paper: "a trend where the robot tends to fill less of the cup as the amount of desired liquid increases",
        rule: Rule::Negative,
    },
    Claim {
        id: "tilted-error",
        claim: "with the camera tilted, pouring still ends within about 20 % of full",
        section: "IV-B (pouring), fig. 13 and text",
        measure: "mean_abs_error_percent",
        paper: "the monitor is physically tilted and the robot could still reasonably accomplish the task (20 % pouring error)",
        rule: Rule::AtMost {
            holds: 20.0,
            partly: 30.0,
        },
    },
    Claim {
        id: "distance-rollouts",
        claim: "along a rollout the distance to the goal frame falls almost monotonically",
        section: DISTANCE,
        measure: "rollout_distance_tau",
        paper: "the L2 distance decreases as the goal is approached ... in an almost monotonic fashion",
        rule: Rule::Falls { holds: -0.8 },
    },
    Claim {
        id: "distance-reference",
        claim: "along a reference sequence the distance to its last frame falls almost monotonically",
        section: DISTANCE,
        measure: "reference_distance_tau",
        paper: "the distance values are respective to the last frame of the sequence; the distance decreases in an almost monotonic fashion",
        rule: Rule::Falls { holds: -0.8 },
    },
    Claim {
        id: "exact-success",
        claim: "the final count equals the goal",
        section: OURS,
        measure: "exact_success",
        paper: "not reported (the paper gives the mean error and its spread per goal)",
        rule: Rule::Ours,
    },
    Claim {
        id: "within-one",
        claim: "the final count is within one object of the goal",
        section: OURS,
        measure: "within_one",
        paper: "not reported",
        rule: Rule::Ours,
    },
    Claim {
        id: "within-one-pour",
        claim: "the final level is within one pour (15 particles) of the goal",
        section: OURS,
        measure: "within_one_pour",
        paper: "not reported",
        rule: Rule::Ours,
    },
    Claim {
        id: "pouring-abs-error",
        claim: "the mean pouring error in % of full",
        section: OURS,
        measure: "mean_abs_error_percent",
        paper: "not reported for the untilted screen",
        rule: Rule::Ours,
    },
    Claim {
        id: "offline-exact",
        claim: "the nearest reference frame has the query's phase",
        section: OURS,
        measure: "reference_1nn_exact",
        paper: "not reported (the paper trains on phases but scores only the closed loop)",
        rule: Rule::Ours,
    },
    Claim {
        id: "offline-within-one",
        claim: "the nearest reference frame is within one phase of the query's",
        section: OURS,
        measure: "reference_1nn_within_one",
        paper: "not reported",
        rule: Rule::Ours,
    },
    Claim {
        id: "offline-voc",
        claim: "the distance to the goal frame orders a sequence's frames",
        section: OURS,
        measure: "value_order_correlation",
        paper: "not reported",
        rule: Rule::Ours,
    },
];

/// The claim named `id`.
///
/// # Panics
/// On an id that is not in [`CLAIMS`] (a programming error).
pub fn claim(id: &str) -> &'static Claim {
    CLAIMS
        .iter()
        .find(|c| c.id == id)
        .unwrap_or_else(|| panic!("no claim {id}"))
}

impl Rule {
    /// The rule in words, as `scorecard.md` shows it.
    pub fn describe(self) -> String {
        match self {
            Self::AtMost { holds, partly } => {
                format!("holds at most {holds}, partly at most {partly}")
            }
            Self::Within { holds, partly } => format!(
                "holds within [{}, {}], partly within [{}, {}]",
                holds.0, holds.1, partly.0, partly.1
            ),
            Self::Falls { holds } => {
                format!("holds at most {holds}, partly below 0")
            }
            Self::Negative => {
                "holds when the whole interval is below 0, partly when only the value is".into()
            }
            Self::Ours => "no verdict: not a claim of the paper".into(),
        }
    }
}
