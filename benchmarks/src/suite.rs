//! Versioned benchmark suites: a TOML spec per suite under `benchmarks/suites/` (compiled in,
//! or any file), and the exact list of trials it stands for.
//!
//! Seeds: trial `t` of a suite is numbered goal-major in the full suite
//! (`t = g * trials_per_goal + j`). It builds its world from `benchmark_seed(seed, t)` and
//! draws its protocol (initial count, camera roll) from a stream derived from that. Reference
//! sequence `r` is the episode of seed `benchmark_seed(seed, 2^62 + r)`, and trial `t` uses
//! reference `t % reference_episodes` (or, where the suite sets `reference_demonstrations = k`,
//! the per-phase mean of references `t % reference_episodes` and the `k - 1` after it).
//! `benchmark_seed` streams never meet the seeds `phasebench datagen` gives episodes. A reduced
//! run (`--tasks-per-goal N`) runs the first `N` trials of each goal of the full suite, with the
//! full suite's seeds, so its rows are rows of the full run.

use std::path::PathBuf;

use phasebench_datagen::WorldVersion;
use phasebench_datagen::appearance::Preset;
use phasebench_datagen::episode::NUM_PHASES;
use phasebench_datagen::sim::pouring::PER_PHASE;
use phasebench_dataset::Task;
use phasebench_dataset::seed::{benchmark_seed, derive_seed};
use phasebench_eval::harness::TrialSpec;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// The suites that ship with phasebench: (id, spec text), newest world version first. Suites of
/// older world versions stay: this build still simulates their worlds, so their results can be
/// checked and re-run.
pub const BUILT_IN: [(&str, &str); 25] = [
    // World version 4 (issue #21): the pouring physics changed; counting is version 3's.
    ("pouring-v4", include_str!("../suites/pouring-v4.toml")),
    (
        "pouring-tilted-v4",
        include_str!("../suites/pouring-tilted-v4.toml"),
    ),
    // pouring-v4 at 96 px.
    (
        "pouring-96-v1",
        include_str!("../suites/pouring-96-v1.toml"),
    ),
    // pouring-tilted-v4 at 96 px.
    (
        "pouring-tilted-96-v1",
        include_str!("../suites/pouring-tilted-96-v1.toml"),
    ),
    // pouring-96-v1 with references averaged over its ten demonstrations.
    (
        "pouring-96-mean-v1",
        include_str!("../suites/pouring-96-mean-v1.toml"),
    ),
    // World version 3 (issue #21).
    ("counting-v3", include_str!("../suites/counting-v3.toml")),
    // counting-v3 at 96 px.
    (
        "counting-96-v1",
        include_str!("../suites/counting-96-v1.toml"),
    ),
    // counting-ood-v3 at 96 px.
    (
        "counting-ood-96-v1",
        include_str!("../suites/counting-ood-96-v1.toml"),
    ),
    // counting-96-v1 with references averaged over its ten demonstrations.
    (
        "counting-96-mean-v1",
        include_str!("../suites/counting-96-mean-v1.toml"),
    ),
    // counting-96-mean-v1 with four looks per decision.
    (
        "counting-96-mean-looks-v1",
        include_str!("../suites/counting-96-mean-looks-v1.toml"),
    ),
    (
        "counting-ood-v3",
        include_str!("../suites/counting-ood-v3.toml"),
    ),
    ("pouring-v3", include_str!("../suites/pouring-v3.toml")),
    (
        "pouring-tilted-v3",
        include_str!("../suites/pouring-tilted-v3.toml"),
    ),
    // The same suites at the paper's 300x300 (configs/paper.toml).
    (
        "counting-300-v2",
        include_str!("../suites/counting-300-v2.toml"),
    ),
    (
        "counting-ood-300-v2",
        include_str!("../suites/counting-ood-300-v2.toml"),
    ),
    (
        "pouring-300-v2",
        include_str!("../suites/pouring-300-v2.toml"),
    ),
    (
        "pouring-tilted-300-v2",
        include_str!("../suites/pouring-tilted-300-v2.toml"),
    ),
    // World version 2 (issue #12).
    ("counting-v2", include_str!("../suites/counting-v2.toml")),
    (
        "counting-ood-v2",
        include_str!("../suites/counting-ood-v2.toml"),
    ),
    ("pouring-v2", include_str!("../suites/pouring-v2.toml")),
    (
        "pouring-tilted-v2",
        include_str!("../suites/pouring-tilted-v2.toml"),
    ),
    (
        "counting-300-v1",
        include_str!("../suites/counting-300-v1.toml"),
    ),
    (
        "counting-ood-300-v1",
        include_str!("../suites/counting-ood-300-v1.toml"),
    ),
    (
        "pouring-300-v1",
        include_str!("../suites/pouring-300-v1.toml"),
    ),
    (
        "pouring-tilted-300-v1",
        include_str!("../suites/pouring-tilted-300-v1.toml"),
    ),
];

/// First stream of the reference episodes (trial streams stay below it).
pub const REFERENCE_STREAM: u64 = 1 << 62;

/// Errors of suites.
#[derive(Debug, thiserror::Error)]
pub enum SuiteError {
    /// Neither a built-in suite nor a readable file.
    #[error(
        "--suite {name:?}: not a built-in suite ({}) nor a readable file: {message}",
        built_in_ids()
    )]
    Unknown {
        /// As given.
        name: String,
        /// Why the file could not be read.
        message: String,
    },
    /// A suite id that names none of this build's suites (where a file is not accepted).
    #[error("suite {0:?} is not one of this build's suites ({ids})", ids = built_in_ids())]
    NotBuiltIn(String),
    /// The spec does not parse or is inconsistent.
    #[error("{source_name}: {message}")]
    Invalid {
        /// The suite id or file.
        source_name: String,
        /// What is wrong (the key at fault).
        message: String,
    },
    /// A bad reduction or shard.
    #[error("{0}")]
    Selection(String),
}

/// How a result file's suite differs from the built-in suite of its id ([`Suite::shipped_as`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ShippedMismatch {
    /// Another spec version.
    Version {
        /// The file's.
        file: u32,
        /// This build's.
        shipped: u32,
    },
    /// Another spec file (SHA-256).
    Spec {
        /// The file's.
        file: String,
        /// This build's.
        shipped: String,
    },
}

impl std::fmt::Display for ShippedMismatch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Version { file, shipped } => write!(
                f,
                "the rows say version {file}, this phasebench's spec is version {shipped}"
            ),
            Self::Spec { file, shipped } => write!(
                f,
                "the rows' spec sha256 {file} is not this phasebench's {shipped}"
            ),
        }
    }
}

fn built_in_ids() -> String {
    BUILT_IN.map(|(id, _)| id).join(", ")
}

/// A suite spec as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuiteSpec {
    /// Suite id, `<name>-v<version>`.
    pub id: String,
    /// Version: any change to the protocol is a new one.
    pub version: u32,
    /// Counting or pouring.
    pub task: Task,
    /// The simulator's world version the suite is defined on
    /// ([`phasebench_datagen::WorldVersion`]); one this build does not simulate is refused.
    pub world_version: u32,
    /// One line on what it measures.
    pub description: String,
    /// Master seed.
    pub seed: u64,
    /// Side of the robot camera's square images.
    pub image_size: u32,
    /// Goal frames (phases) of the reference sequence.
    pub goal_phases: Vec<u16>,
    /// Trials per goal in the full suite.
    pub trials_per_goal: u32,
    /// Most policy steps per trial.
    pub step_cap: u32,
    /// Reference sequences (held-out episodes) the trials share round-robin.
    pub reference_episodes: u32,
    /// Demonstrations a trial's reference averages: the per-phase mean embedding of this many
    /// reference episodes, the trial's own and the next ones round-robin
    /// ([`phasebench_eval::harness::mean_references`]). Absent: one, the paper's protocol.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_demonstrations: Option<u32>,
    /// Viewpoints the counting robot looks from before each decision, the policy deciding on
    /// the mean of their embeddings ([`phasebench_eval::harness::HarnessConfig::looks`]). Absent:
    /// one, the paper's protocol. Pouring's camera does not move, so more than one is refused
    /// there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub looks: Option<u32>,
    /// Appearance preset of the trials' worlds.
    pub world_preset: Preset,
    /// Appearance preset of the reference episodes.
    pub reference_preset: Preset,
    /// Pouring: the initial fill, uniform in `[min, max]` particles.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial_particles: Option<[u32; 2]>,
    /// Pouring: the camera rolled by a magnitude uniform in `[min, max]` degrees, either way
    /// (default: the appearance's own small roll).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_roll_deg: Option<[f32; 2]>,
}

/// A loaded suite: the spec and where it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Suite {
    /// The spec.
    pub spec: SuiteSpec,
    /// SHA-256 of the spec file's bytes.
    pub sha256: String,
    /// The built-in id or the file it was read from.
    pub source: String,
}

/// Which trials of a suite to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Selection {
    /// Trials per goal (`None`: the full suite).
    pub tasks_per_goal: Option<u32>,
    /// This shard, of `num_shards` (`0` of `1`: everything).
    pub shard_index: u32,
    /// Shards the selection is split into (trial `k` of the selection goes to shard
    /// `k % num_shards`).
    pub num_shards: u32,
}

impl Default for Selection {
    fn default() -> Self {
        Self {
            tasks_per_goal: None,
            shard_index: 0,
            num_shards: 1,
        }
    }
}

impl Suite {
    /// A built-in suite by id, or a spec file.
    pub fn load(name: &str) -> Result<Self, SuiteError> {
        if let Some((id, text)) = BUILT_IN.iter().find(|(id, _)| *id == name) {
            return Self::parse(text, id);
        }
        let path = PathBuf::from(name);
        let text = std::fs::read_to_string(&path).map_err(|e| SuiteError::Unknown {
            name: name.to_string(),
            message: e.to_string(),
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// A built-in suite by id, never a file: what a result file names is untrusted, and is
    /// checked against the suites this build ships.
    pub fn built_in(id: &str) -> Result<Self, SuiteError> {
        match BUILT_IN.iter().find(|(i, _)| *i == id) {
            Some((id, text)) => Self::parse(text, id),
            None => Err(SuiteError::NotBuiltIn(id.to_string())),
        }
    }

    /// The built-in suite a result file names (by `id`), with what the file's `version` and
    /// spec `sha256` say that this build's spec does not (empty: the same suite). The one
    /// rule behind `leaderboard verify` and the leaderboard's refusal of a foreign spec.
    pub fn shipped_as(
        id: &str,
        version: u32,
        sha256: &str,
    ) -> Result<(Self, Vec<ShippedMismatch>), SuiteError> {
        let suite = Self::built_in(id)?;
        let mut differences = Vec::new();
        if suite.spec.version != version {
            differences.push(ShippedMismatch::Version {
                file: version,
                shipped: suite.spec.version,
            });
        }
        if suite.sha256 != sha256 {
            differences.push(ShippedMismatch::Spec {
                file: sha256.to_string(),
                shipped: suite.sha256.clone(),
            });
        }
        Ok((suite, differences))
    }

    /// Parses and checks a spec; `source` names it in errors.
    pub fn parse(text: &str, source: &str) -> Result<Self, SuiteError> {
        let invalid = |message: String| SuiteError::Invalid {
            source_name: source.to_string(),
            message,
        };
        let spec: SuiteSpec = toml::from_str(text).map_err(|e| invalid(e.to_string()))?;
        let frames = NUM_PHASES;
        if spec.goal_phases.is_empty() || spec.goal_phases.iter().any(|&g| g >= frames) {
            return Err(invalid(format!(
                "goal_phases must be phases of the {frames}-frame reference sequence, got {:?}",
                spec.goal_phases
            )));
        }
        for (key, value) in [
            ("trials_per_goal", spec.trials_per_goal),
            ("step_cap", spec.step_cap),
            ("reference_episodes", spec.reference_episodes),
            ("image_size", spec.image_size),
        ] {
            if value == 0 {
                return Err(invalid(format!("{key} must be positive")));
            }
        }
        if let Some(d) = spec.reference_demonstrations
            && !(1..=spec.reference_episodes).contains(&d)
        {
            return Err(invalid(format!(
                "reference_demonstrations = {d}: a reference averages 1 to reference_episodes = {} demonstrations",
                spec.reference_episodes
            )));
        }
        match (spec.looks, spec.task) {
            (Some(0), _) => {
                return Err(invalid(
                    "looks = 0: a decision needs at least one look".into(),
                ));
            }
            (Some(l), Task::Pouring) if l > 1 => {
                return Err(invalid(format!(
                    "looks = {l}: the pouring robot's camera does not move, so every look would be the same image"
                )));
            }
            _ => {}
        }
        if let Err(e) = WorldVersion::try_from(spec.world_version) {
            return Err(invalid(format!(
                "world_version = {}: {e}; the suite's seeds would give other worlds",
                spec.world_version
            )));
        }
        if !spec.id.ends_with(&format!("-v{}", spec.version)) {
            return Err(invalid(format!(
                "id {:?} must end in -v{} (its version)",
                spec.id, spec.version
            )));
        }
        match spec.task {
            Task::Counting
                if spec.initial_particles.is_some() || spec.camera_roll_deg.is_some() =>
            {
                return Err(invalid(
                    "initial_particles and camera_roll_deg are pouring keys".into(),
                ));
            }
            Task::Pouring => match spec.initial_particles {
                Some([lo, hi]) if lo <= hi => {}
                _ => {
                    return Err(invalid(
                        "pouring needs initial_particles = [min, max] with min <= max".into(),
                    ));
                }
            },
            Task::Counting => {}
        }
        Ok(Self {
            spec,
            sha256: hex::encode(Sha256::digest(text.as_bytes())),
            source: source.to_string(),
        })
    }

    /// Trials in the full suite.
    pub fn len(&self) -> u64 {
        self.spec.goal_phases.len() as u64 * u64::from(self.spec.trials_per_goal)
    }

    /// Whether the suite has no trials (never, once parsed).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The count goal phase `phase` of a reference stands for: objects in C (counting), or
    /// particles (pouring).
    pub fn goal_count(&self, phase: u16) -> u32 {
        match self.spec.task {
            Task::Counting => u32::from(NUM_PHASES - 1 - phase),
            Task::Pouring => u32::from(phase) * u32::try_from(PER_PHASE).expect("23"),
        }
    }

    /// The world version the suite simulates (checked when parsed).
    pub fn world_version(&self) -> WorldVersion {
        WorldVersion::try_from(self.spec.world_version).expect("checked when parsed")
    }

    /// Seeds of the reference episodes.
    pub fn reference_seeds(&self) -> Vec<u64> {
        (0..u64::from(self.spec.reference_episodes))
            .map(|r| benchmark_seed(self.spec.seed, REFERENCE_STREAM + r))
            .collect()
    }

    /// Demonstrations each trial's reference averages (1 unless the spec says otherwise).
    pub fn reference_demonstrations(&self) -> usize {
        self.spec.reference_demonstrations.map_or(1, |d| d as usize)
    }

    /// Viewpoints looked from before each decision: [`SuiteSpec::looks`], 1 where absent.
    pub fn looks(&self) -> u32 {
        self.spec.looks.unwrap_or(1)
    }

    /// The suite's reference sequences ([`Self::reference_seeds`]) rendered and embedded with
    /// `embedder`, each the mean of [`Self::reference_demonstrations`] of them.
    pub fn build_references(
        &self,
        renderer: &mut phasebench_datagen::render::Renderer,
        embedder: &dyn phasebench_eval::embedder::Embedder,
    ) -> Result<Vec<phasebench_eval::harness::Reference>, phasebench_eval::harness::HarnessError>
    {
        let references = phasebench_eval::harness::build_references(
            self.spec.task,
            &self.reference_seeds(),
            self.spec.reference_preset,
            self.spec.image_size,
            self.world_version(),
            renderer,
            embedder,
        )?;
        Ok(phasebench_eval::harness::mean_references(
            references,
            self.reference_demonstrations(),
        ))
    }

    /// Trial `t` of the full suite.
    pub fn trial(&self, t: u64) -> TrialSpec {
        let s = &self.spec;
        let per_goal = u64::from(s.trials_per_goal);
        let goal_phase = s.goal_phases[usize::try_from(t / per_goal).expect("small")];
        let goal_count = self.goal_count(goal_phase);
        // The world is seeded from the benchmark namespace itself; the protocol draws come from
        // a stream derived from it.
        let seed = benchmark_seed(s.seed, t);
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, 1));
        let initial_count = match (s.task, s.initial_particles) {
            // Uniform over the other 15 values of 0..=15.
            (Task::Counting, _) => {
                let k = rng.random_range(0..u32::from(NUM_PHASES) - 1);
                if k >= goal_count { k + 1 } else { k }
            }
            (Task::Pouring, Some([lo, hi])) => rng.random_range(lo..=hi),
            (Task::Pouring, None) => unreachable!("checked when parsed"),
        };
        let roll = s.camera_roll_deg.map(|[lo, hi]| {
            let magnitude = if hi > lo {
                rng.random_range(lo..hi)
            } else {
                lo
            };
            let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            (sign * magnitude).to_radians()
        });
        TrialSpec {
            index: t,
            seed,
            goal_phase,
            goal_count,
            initial_count,
            reference: usize::try_from(t % u64::from(s.reference_episodes)).expect("small"),
            preset: s.world_preset,
            roll,
        }
    }

    /// The trials `selection` picks, in suite order.
    pub fn trials(&self, selection: Selection) -> Result<Vec<TrialSpec>, SuiteError> {
        let per_goal = self.spec.trials_per_goal;
        let n = selection.tasks_per_goal.unwrap_or(per_goal);
        if n == 0 || n > per_goal {
            return Err(SuiteError::Selection(format!(
                "--tasks-per-goal {n}: {} has 1 to {per_goal} tasks per goal",
                self.spec.id
            )));
        }
        if selection.num_shards == 0 || selection.shard_index >= selection.num_shards {
            return Err(SuiteError::Selection(format!(
                "--shard-index {} --num-shards {}: the index must be below the number of shards",
                selection.shard_index, selection.num_shards
            )));
        }
        let goals = self.spec.goal_phases.len() as u64;
        Ok((0..goals)
            .flat_map(|g| (0..u64::from(n)).map(move |j| g * u64::from(per_goal) + j))
            .enumerate()
            .filter(|(k, _)| {
                *k as u64 % u64::from(selection.num_shards) == u64::from(selection.shard_index)
            })
            .map(|(_, t)| self.trial(t))
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_result_files_suite_is_the_shipped_one_or_each_difference_is_named() {
        let shipped = Suite::built_in("counting-v3").unwrap();
        let (suite, none) =
            Suite::shipped_as("counting-v3", shipped.spec.version, &shipped.sha256).unwrap();
        assert_eq!(
            (suite.sha256.as_str(), none),
            (shipped.sha256.as_str(), vec![])
        );
        let (_, both) = Suite::shipped_as("counting-v3", 9, "ab").unwrap();
        assert_eq!(
            both,
            vec![
                ShippedMismatch::Version {
                    file: 9,
                    shipped: shipped.spec.version
                },
                ShippedMismatch::Spec {
                    file: "ab".into(),
                    shipped: shipped.sha256.clone()
                },
            ]
        );
        assert!(both[0].to_string().contains("version 9"));
        assert!(matches!(
            Suite::shipped_as("counting-v9", 1, "ab"),
            Err(SuiteError::NotBuiltIn(_))
        ));
    }

    #[test]
    fn built_in_suites_parse_and_say_what_they_hold() {
        for (id, _) in BUILT_IN {
            let suite = Suite::load(id).unwrap();
            assert_eq!(suite.spec.id, id);
            assert_eq!(suite.sha256.len(), 64);
        }
        // The mean-reference suites are their single-demonstration suites' trials.
        for (mean, single) in [
            ("counting-96-mean-v1", "counting-96-v1"),
            ("pouring-96-mean-v1", "pouring-96-v1"),
        ] {
            let (m, s) = (Suite::load(mean).unwrap(), Suite::load(single).unwrap());
            assert_eq!(m.reference_demonstrations(), 10);
            assert_eq!(s.reference_demonstrations(), 1);
            assert_eq!(
                m.trials(Selection::default()).unwrap(),
                s.trials(Selection::default()).unwrap()
            );
            assert_eq!(m.reference_seeds(), s.reference_seeds());
        }
        let (looks, mean) = (
            Suite::load("counting-96-mean-looks-v1").unwrap(),
            Suite::load("counting-96-mean-v1").unwrap(),
        );
        assert_eq!((looks.looks(), mean.looks()), (4, 1));
        assert_eq!(looks.reference_demonstrations(), 10);
        assert_eq!(
            looks.trials(Selection::default()).unwrap(),
            mean.trials(Selection::default()).unwrap()
        );
        // The 96 px suites are their 64 px suites' trials, rendered larger.
        for (big, small) in [
            ("counting-96-v1", "counting-v3"),
            ("counting-ood-96-v1", "counting-ood-v3"),
            ("pouring-96-v1", "pouring-v4"),
            ("pouring-tilted-96-v1", "pouring-tilted-v4"),
        ] {
            let (b, s) = (Suite::load(big).unwrap(), Suite::load(small).unwrap());
            assert_eq!((b.spec.image_size, s.spec.image_size), (96, 64), "{big}");
            assert_eq!(b.spec.world_version, s.spec.world_version, "{big}");
            // The trials carry the world preset and the camera roll; the protocol besides them:
            assert_eq!(
                (
                    b.spec.step_cap,
                    b.spec.reference_episodes,
                    b.spec.reference_preset
                ),
                (
                    s.spec.step_cap,
                    s.spec.reference_episodes,
                    s.spec.reference_preset
                ),
                "{big}"
            );
            assert_eq!((b.looks(), b.reference_demonstrations()), (1, 1), "{big}");
            assert_eq!(
                b.trials(Selection::default()).unwrap(),
                s.trials(Selection::default()).unwrap(),
                "{big}"
            );
            assert_eq!(b.reference_seeds(), s.reference_seeds(), "{big}");
        }
        let c = Suite::load("counting-v2").unwrap();
        assert_eq!(c.len(), 800);
        let p = Suite::load("pouring-v2").unwrap();
        assert_eq!(p.len(), 260);
        assert_eq!(p.goal_count(12), 276);
        assert_eq!(c.goal_count(15), 0);
    }

    #[test]
    fn trials_follow_the_protocol() {
        let c = Suite::load("counting-v2").unwrap();
        let all = c.trials(Selection::default()).unwrap();
        assert_eq!(all.len(), 800);
        let mut starts = [0u32; 16];
        for t in &all {
            assert_ne!(t.initial_count, t.goal_count, "{t:?}");
            assert!(t.initial_count <= 15);
            starts[t.initial_count as usize] += 1;
        }
        // Every initial count occurs, about 50 times each.
        assert!(starts.iter().all(|&n| (25..=80).contains(&n)), "{starts:?}");
        // Reduced: the first N of each goal, the same trials as the full suite's.
        let reduced = c
            .trials(Selection {
                tasks_per_goal: Some(2),
                ..Selection::default()
            })
            .unwrap();
        assert_eq!(reduced.len(), 32);
        assert_eq!(reduced[2], all[50]);
        // Shards partition the selection.
        let mut shards: Vec<TrialSpec> = (0..3)
            .flat_map(|i| {
                c.trials(Selection {
                    tasks_per_goal: Some(2),
                    shard_index: i,
                    num_shards: 3,
                })
                .unwrap()
            })
            .collect();
        shards.sort_by_key(|t| t.index);
        assert_eq!(shards, reduced);
        // Tilted pouring: the same worlds as pouring-v2, rolled 15-25 degrees.
        let (p, tilted) = (
            Suite::load("pouring-v2").unwrap(),
            Suite::load("pouring-tilted-v2").unwrap(),
        );
        for t in 0..40 {
            let (a, b) = (p.trial(t), tilted.trial(t));
            assert_eq!((a.seed, a.initial_count), (b.seed, b.initial_count));
            assert!(a.roll.is_none());
            let roll = b.roll.unwrap().to_degrees().abs();
            assert!((15.0..=25.0).contains(&roll), "{roll}");
        }
        // pouring-v4: pouring-v3's trials (seeds, initial fills, goals) on world version 4.
        let (v3, v4) = (
            Suite::load("pouring-v3").unwrap(),
            Suite::load("pouring-v4").unwrap(),
        );
        assert_eq!(v4.world_version(), WorldVersion::V4);
        assert_eq!(v3.world_version(), WorldVersion::V3);
        assert_eq!(v3.len(), v4.len());
        for t in 0..v3.len() {
            let (a, b) = (v3.trial(t), v4.trial(t));
            assert_eq!(
                (a.seed, a.initial_count, a.goal_count),
                (b.seed, b.initial_count, b.goal_count)
            );
        }
        assert_eq!(v3.reference_seeds(), v4.reference_seeds());
        let at96 = Suite::load("pouring-96-v1").unwrap();
        assert_eq!(at96.world_version(), WorldVersion::V4);
        assert_eq!((at96.spec.image_size, v4.spec.image_size), (96, 64));
        assert_eq!(at96.trial(100).seed, v4.trial(100).seed);
        let (c96, c64) = (
            Suite::load("counting-96-v1").unwrap(),
            Suite::load("counting-v3").unwrap(),
        );
        assert_eq!(c96.world_version(), WorldVersion::V3);
        assert_eq!((c96.spec.image_size, c64.spec.image_size), (96, 64));
        assert_eq!(c96.len(), c64.len());
        for t in [0, 399, c64.len() - 1] {
            let (a, b) = (c96.trial(t), c64.trial(t));
            assert_eq!(
                (a.seed, a.initial_count, a.goal_count),
                (b.seed, b.initial_count, b.goal_count)
            );
        }
        assert_eq!(c96.reference_seeds(), c64.reference_seeds());
        // Trial seeds are not episode seeds, and references are not trials.
        let refs = c.reference_seeds();
        assert!(all.iter().all(|t| !refs.contains(&t.seed)));
    }

    #[test]
    fn bad_specs_and_selections_name_the_key() {
        let (_, text) = BUILT_IN
            .iter()
            .find(|(id, _)| *id == "counting-v3")
            .expect("counting-v3 ships");
        let e = Suite::parse(&text.replace("step_cap = 40", "step_cap = 0"), "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.toml") && e.contains("step_cap"), "{e}");
        let e = Suite::parse(&format!("{text}\nstep_limit = 3\n"), "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("step_limit"), "{e}");
        // A suite defined on other worlds than this build simulates is refused.
        let e = Suite::parse(
            &text.replace("world_version = 3", "world_version = 1"),
            "old.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("old.toml") && e.contains("world_version = 1"),
            "{e}"
        );
        // A reference averages 1 to reference_episodes demonstrations.
        for d in [0, 11] {
            let e = Suite::parse(
                &format!("{text}\nreference_demonstrations = {d}\n"),
                "mean.toml",
            )
            .unwrap_err()
            .to_string();
            assert!(
                e.contains("mean.toml") && e.contains(&format!("reference_demonstrations = {d}")),
                "{e}"
            );
        }
        let ten = Suite::parse(&format!("{text}\nreference_demonstrations = 10\n"), "m").unwrap();
        assert_eq!(ten.reference_demonstrations(), 10);
        assert_eq!(
            Suite::parse(text, "m").unwrap().reference_demonstrations(),
            1
        );
        let e = Suite::load("counting-v9").unwrap_err().to_string();
        assert!(
            e.contains("counting-v9") && e.contains("counting-v2"),
            "{e}"
        );
        let c = Suite::load("counting-v2").unwrap();
        let e = c
            .trials(Selection {
                tasks_per_goal: Some(51),
                ..Selection::default()
            })
            .unwrap_err()
            .to_string();
        assert!(e.contains("--tasks-per-goal 51"), "{e}");
    }

    #[test]
    fn looks_are_positive_and_only_where_the_camera_moves() {
        let text = |id: &str| {
            BUILT_IN
                .iter()
                .find(|(i, _)| *i == id)
                .map(|(_, t)| *t)
                .expect("ships")
        };
        let counting = text("counting-96-v1");
        assert_eq!(Suite::parse(counting, "c").unwrap().looks(), 1);
        let four = Suite::parse(&format!("{counting}\nlooks = 4\n"), "c").unwrap();
        assert_eq!(four.looks(), 4);
        let e = Suite::parse(&format!("{counting}\nlooks = 0\n"), "zero.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("zero.toml") && e.contains("looks = 0"), "{e}");
        let pouring = text("pouring-96-v1");
        assert_eq!(
            Suite::parse(&format!("{pouring}\nlooks = 1\n"), "p")
                .unwrap()
                .looks(),
            1
        );
        let e = Suite::parse(&format!("{pouring}\nlooks = 2\n"), "pour.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("pour.toml") && e.contains("camera does not move"),
            "{e}"
        );
    }
}
