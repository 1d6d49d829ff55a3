//! The scorecard: each claim of the paper checked against held-out results, side by side with
//! our stricter numbers.
//!
//! One row per (claim, embedder, suite) for every embedder with a complete result on a suite
//! whose protocol is the paper's (one reference sequence, one look, training worlds; tilted
//! pouring suites for the tilted claim), and per offline report on a held-out split (`test`,
//! `test_ood`). Every row holds the measure (defined in `docs/scorecard.md`, and in
//! [`CLAIMS`]), its value with the 95 % interval of the leaderboard's stratified bootstrap
//! (resampling trials within their goals, or query episodes offline), the paper's statement and
//! a verdict by the claim's [`Rule`]; our stricter numbers ([`Rule::Ours`]) carry no verdict.
//!
//! The inputs are checked as the leaderboard checks them ([`super::build_from`] runs first:
//! mixed suite versions, foreign specs and incomplete selections are refused).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use phasebench_dataset::Task;
use phasebench_eval::offline::OfflineReport;
use phasebench_metrics::kendall_tau_b;
use serde::{Deserialize, Serialize};

mod claims;

pub use claims::{CLAIMS, Claim, Rule, Verdict, claim};

use super::bootstrap::{interval_seed, pooled_mean, stratified_bootstrap};
use super::render::{cell, prepare_outputs, write_text};
use super::{KnownRuns, Leaderboard, LeaderboardError, Options, ResultSet, Table, file_err};
use crate::results::{TrialRow, error_percent_of};
use crate::run::mean_std;
use crate::suite::Suite;

/// Version of `scorecard.json`.
pub const SCORECARD_FORMAT: &str = "1";

/// The splits a scorecard reads offline reports of: held out, never looked at by a choice.
pub const HELD_OUT_SPLITS: [&str; 2] = ["test", "test_ood"];

/// One row: a claim checked on one embedder's results on one suite (or offline report).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScoreRow {
    /// The claim's machine name ([`Claim::id`]).
    pub id: String,
    /// The claim in our words.
    pub claim: String,
    /// Where the paper makes it.
    pub section: String,
    /// The measure ([`Claim::measure`]).
    pub measure: String,
    /// Who: a shipped model's or a named run's directory name, a baseline's name, else the
    /// last part of the spec (escaped: a result file is the submitter's text).
    pub embedder: String,
    /// The embedder spec the result names (escaped).
    pub spec: String,
    /// The suite id, or `offline DATASET SPLIT`.
    pub suite: String,
    /// The value (NaN where undefined: `null` in JSON).
    #[serde(deserialize_with = "phasebench_metrics::nan_if_null")]
    pub value: f64,
    /// Lower end of the 95 % interval (`None`: the inputs hold no units to resample).
    pub ci_low: Option<f64>,
    /// Upper end.
    pub ci_high: Option<f64>,
    /// Where along the suite the value is taken (`n_goal 12`), when it is one of several.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<String>,
    /// The paper's statement.
    pub paper: String,
    /// The verdict by the claim's rule (`None`: our numbers, or an undefined value).
    pub verdict: Option<Verdict>,
}

/// A whole scorecard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scorecard {
    /// [`SCORECARD_FORMAT`].
    pub format: String,
    /// How the intervals were computed.
    pub options: Options,
    /// Rows, in [`CLAIMS`] order, then by suite and embedder.
    pub rows: Vec<ScoreRow>,
    /// Inputs read but not scored, each with the reason (a suite of another protocol, an
    /// offline report on a split that is not held out).
    pub left_out: Vec<String>,
}

/// What a suite's protocol lets the scorecard check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Protocol {
    Counting,
    Pouring,
    Tilted,
}

/// The paper's protocol (one reference sequence, one look, training worlds), or why not.
fn protocol(suite: &Suite) -> Result<Protocol, String> {
    use phasebench_datagen::appearance::Preset;
    let s = &suite.spec;
    if s.world_preset != Preset::Train {
        return Err("its worlds are out of distribution; the paper's claims are about the training distribution (see the leaderboard)".into());
    }
    if suite.reference_demonstrations() != 1 || suite.looks() != 1 {
        return Err(format!(
            "its protocol is not the paper's ({} demonstrations averaged into the reference, {} look(s) per decision)",
            suite.reference_demonstrations(),
            suite.looks()
        ));
    }
    Ok(match (s.task, s.camera_roll_deg.is_some()) {
        (Task::Counting, _) => Protocol::Counting,
        (Task::Pouring, false) => Protocol::Pouring,
        (Task::Pouring, true) => Protocol::Tilted,
    })
}

fn mean(v: &[f64]) -> f64 {
    mean_std(v).0
}

/// Twice the standard deviation (divisor n, as [`super::GoalStats::std_error`]).
fn two_sigma(v: &[f64]) -> f64 {
    2.0 * mean_std(v).1
}

/// The index and value of the largest `f(stratum)`; the first on a tie.
fn argmax(strata: &[Vec<f64>], f: &dyn Fn(&[f64]) -> f64) -> (usize, f64) {
    strata
        .iter()
        .map(|v| f(v))
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |best, (h, x)| {
            if x > best.1 { (h, x) } else { best }
        })
}

/// The distance to the goal frame along rollouts, relative to each trial's first step: per
/// policy step, the mean and standard deviation over the trials that reached it, for the steps
/// at least a quarter of the trials reached. The curve the distance-to-go figure draws and the
/// `rollout_distance_tau` measure reads (one copy of the rule).
pub fn rollout_distance_curve(trials: &[&TrialRow]) -> Vec<(f64, f64)> {
    let longest = trials
        .iter()
        .map(|t| t.distance_to_goal.len())
        .max()
        .unwrap_or(0);
    (0..longest)
        .map_while(|k| {
            let v: Vec<f64> = trials
                .iter()
                .filter_map(|t| {
                    let d0 = f64::from(*t.distance_to_goal.first()?);
                    let d = f64::from(*t.distance_to_goal.get(k)?);
                    (d0 > 0.0).then(|| d / d0)
                })
                .collect();
            (v.len() * 4 >= trials.len() && !v.is_empty()).then(|| mean_std(&v))
        })
        .collect()
}

/// Kendall's τ-b of a curve's means against their index (NaN when undefined).
#[expect(
    clippy::cast_precision_loss,
    reason = "step and phase indices, below 2^52"
)]
fn tau_of(means: &[f64]) -> f64 {
    let x: Vec<f64> = (0..means.len()).map(|i| i as f64).collect();
    kendall_tau_b(&x, means).unwrap_or(f64::NAN)
}

/// What one row's trials give the claims of its suite.
struct Trials<'a> {
    /// By goal phase, in goal-phase order.
    strata: Vec<Vec<&'a TrialRow>>,
    /// The goal count of each stratum.
    counts: Vec<u32>,
    /// The row's trials in stratum order: what a trial index in a resample stands for.
    flat: Vec<&'a TrialRow>,
}

impl<'a> Trials<'a> {
    fn new(trials: &[&'a TrialRow]) -> Self {
        let mut by_goal: BTreeMap<u32, Vec<&TrialRow>> = BTreeMap::new();
        for t in trials {
            by_goal.entry(t.goal_phase).or_default().push(t);
        }
        let counts = by_goal.values().map(|v| v[0].goal_count).collect();
        let strata: Vec<Vec<&TrialRow>> = by_goal.into_values().collect();
        let flat = strata.iter().flatten().copied().collect();
        Self {
            strata,
            counts,
            flat,
        }
    }

    /// One number per trial, by stratum.
    fn column(&self, f: &dyn Fn(&TrialRow) -> f64) -> Vec<Vec<f64>> {
        self.strata
            .iter()
            .map(|v| v.iter().map(|t| f(t)).collect())
            .collect()
    }

    /// Each trial's index in [`Self::flat`], by stratum: the values a bootstrap of a statistic
    /// over whole trials (a curve) resamples.
    #[expect(clippy::cast_precision_loss, reason = "trial counts far below 2^52")]
    fn indices(&self) -> Vec<Vec<f64>> {
        let mut i = 0usize;
        self.strata
            .iter()
            .map(|v| {
                v.iter()
                    .map(|_| {
                        i += 1;
                        (i - 1) as f64
                    })
                    .collect()
            })
            .collect()
    }
}

/// `100 * count / full`: the results module's rule for an error in % of full.
fn percent_of_full(count: u32) -> f64 {
    error_percent_of(Task::Pouring, i32::try_from(count).unwrap_or(i32::MAX)).unwrap_or(f64::NAN)
}

/// The rows one embedder's complete trials on one suite give.
struct RowContext<'a> {
    suite: &'a str,
    embedder: &'a str,
    spec: &'a str,
    options: Options,
}

impl RowContext<'_> {
    /// A row of claim `id`: the value on every unit, the percentile interval of `statistic`
    /// over `strata` (none when `strata` is `None`), the verdict by the claim's rule.
    fn row(
        &self,
        id: &str,
        value: f64,
        strata: Option<(&[Vec<f64>], &super::bootstrap::Statistic<'_>)>,
        at: Option<String>,
    ) -> ScoreRow {
        let c = claim(id);
        let interval = strata.map(|(strata, statistic)| {
            let seed = interval_seed(self.options.seed, &["scorecard", self.suite, self.spec, id]);
            stratified_bootstrap(strata, statistic, self.options, seed)
        });
        let (ci_low, ci_high) = (interval.map(|i| i.0), interval.map(|i| i.1));
        ScoreRow {
            id: c.id.into(),
            claim: c.claim.into(),
            section: c.section.into(),
            measure: c.measure.into(),
            embedder: self.embedder.into(),
            spec: phasebench_dataset::text::printable(self.spec).into_owned(),
            suite: self.suite.into(),
            value,
            ci_low,
            ci_high,
            at,
            paper: c.paper.into(),
            verdict: c.rule.verdict(value, ci_high),
        }
    }
}

/// The largest |mean| over strata.
fn max_abs_mean(s: &[Vec<f64>]) -> f64 {
    argmax(s, &|v| mean(v).abs()).1
}

/// The claims of a paper-protocol suite on one embedder's trials.
fn closed_loop_rows(
    ctx: &RowContext<'_>,
    protocol: Protocol,
    trials: &Trials<'_>,
) -> Vec<ScoreRow> {
    let mut rows = match protocol {
        Protocol::Counting => counting_rows(ctx, trials),
        Protocol::Pouring => pouring_rows(ctx, trials),
        Protocol::Tilted => {
            let percent = trials.column(&|t| t.error_percent.unwrap_or(f64::NAN).abs());
            vec![ctx.row(
                "tilted-error",
                pooled_mean(&percent),
                Some((&percent, &pooled_mean)),
                None,
            )]
        }
    };
    if protocol != Protocol::Tilted {
        rows.push(rollout_distance_row(ctx, trials));
    }
    rows.extend(our_rows(ctx, protocol, trials));
    rows
}

/// The smallest and largest of some spreads.
fn span(spreads: impl Iterator<Item = f64>) -> (f64, f64) {
    spreads.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    })
}

/// `counting-bias` and `counting-spread-peak`.
fn counting_rows(ctx: &RowContext<'_>, trials: &Trials<'_>) -> Vec<ScoreRow> {
    let error = trials.column(&|t| f64::from(t.error));
    let (h, v) = argmax(&error, &|v| mean(v).abs());
    let bias = ctx.row(
        "counting-bias",
        v,
        Some((&error, &max_abs_mean)),
        Some(format!("n_goal {}", trials.counts[h])),
    );
    let counts = &trials.counts;
    // The goal whose spread is largest; undefined where every goal's is the same.
    let peak = |s: &[Vec<f64>]| {
        let (h, top) = argmax(s, &two_sigma);
        let (bottom, _) = span(s.iter().map(|v| two_sigma(v)));
        if top > bottom {
            f64::from(counts[h])
        } else {
            f64::NAN
        }
    };
    let (lo, hi) = span(error.iter().map(|v| two_sigma(v)));
    let value = peak(&error);
    let spread = ctx.row(
        "counting-spread-peak",
        value,
        value
            .is_finite()
            .then_some((error.as_slice(), &peak as &super::bootstrap::Statistic<'_>)),
        Some(format!("2σ {lo:.2}-{hi:.2} over goals")),
    );
    vec![bias, spread]
}

/// `pouring-bias`, `pouring-spread` and `pouring-under-pour`.
fn pouring_rows(ctx: &RowContext<'_>, trials: &Trials<'_>) -> Vec<ScoreRow> {
    let error = trials.column(&|t| f64::from(t.error));
    let (h, v) = argmax(&error, &|v| mean(v).abs());
    let bias = ctx.row(
        "pouring-bias",
        v,
        Some((&error, &max_abs_mean)),
        Some(format!(
            "{} particles ({:.0} % of full)",
            trials.counts[h],
            percent_of_full(trials.counts[h])
        )),
    );
    let levels = |keep: &dyn Fn(u32) -> bool| -> Vec<Vec<f64>> {
        error
            .iter()
            .zip(&trials.counts)
            .filter(|(_, c)| keep(**c))
            .map(|(v, _)| v.clone())
            .collect()
    };
    // Levels above the empty cup; the smallest spread floored at one pour.
    let above = levels(&|c| c > 0);
    let ratio = |s: &[Vec<f64>]| {
        let (lo, hi) = span(s.iter().map(|v| two_sigma(v)));
        hi / lo.max(f64::from(POUR))
    };
    let (lo, hi) = span(above.iter().map(|v| two_sigma(v)));
    let spread = ctx.row(
        "pouring-spread",
        if above.is_empty() {
            f64::NAN
        } else {
            ratio(&above)
        },
        (!above.is_empty())
            .then_some((above.as_slice(), &ratio as &super::bootstrap::Statistic<'_>)),
        Some(format!("2σ {lo:.0}-{hi:.0} particles above empty")),
    );
    let high = levels(&|c| percent_of_full(c) >= 60.0 - 1e-9);
    let pooled: &super::bootstrap::Statistic<'_> = &pooled_mean;
    let under = ctx.row(
        "pouring-under-pour",
        if high.is_empty() {
            f64::NAN
        } else {
            pooled_mean(&high)
        },
        (!high.is_empty()).then_some((high.as_slice(), pooled)),
        Some(format!("{} levels at 60 % of full or above", high.len())),
    );
    vec![bias, spread, under]
}

/// `distance-rollouts`: the bootstrap resamples whole trials (their indices).
fn rollout_distance_row(ctx: &RowContext<'_>, trials: &Trials<'_>) -> ScoreRow {
    let flat = &trials.flat;
    let tau = |s: &[Vec<f64>]| {
        #[expect(
            clippy::cast_possible_truncation,
            clippy::cast_sign_loss,
            reason = "the values are trial indices"
        )]
        let picked: Vec<&TrialRow> = s.iter().flatten().map(|&i| flat[i as usize]).collect();
        let means: Vec<f64> = rollout_distance_curve(&picked)
            .iter()
            .map(|p| p.0)
            .collect();
        tau_of(&means)
    };
    let indices = trials.indices();
    let steps = rollout_distance_curve(flat).len();
    ctx.row(
        "distance-rollouts",
        tau(&indices),
        (steps > 1).then_some((indices.as_slice(), &tau as &super::bootstrap::Statistic<'_>)),
        Some(format!("{steps} policy steps")),
    )
}

/// Our stricter closed-loop numbers: exact and within one (counting), within one pour and the
/// mean |error| in % of full (pouring).
fn our_rows(ctx: &RowContext<'_>, protocol: Protocol, trials: &Trials<'_>) -> Vec<ScoreRow> {
    let pooled: &super::bootstrap::Statistic<'_> = &pooled_mean;
    let share = |id: &str, f: &dyn Fn(&TrialRow) -> bool| {
        let v = trials.column(&|t| f64::from(u8::from(f(t))));
        ctx.row(id, pooled_mean(&v), Some((&v, pooled)), None)
    };
    match protocol {
        Protocol::Counting => vec![
            share("exact-success", &|t| t.success),
            share("within-one", &|t| t.error.abs() <= 1),
        ],
        Protocol::Pouring => {
            let percent = trials.column(&|t| t.error_percent.unwrap_or(f64::NAN).abs());
            vec![
                share("within-one-pour", &|t| t.success),
                ctx.row(
                    "pouring-abs-error",
                    pooled_mean(&percent),
                    Some((&percent, pooled)),
                    None,
                ),
            ]
        }
        Protocol::Tilted => vec![share("within-one-pour", &|t| t.success)],
    }
}

/// The particles of one pour (the controller's step): the floor of the pouring spread ratio.
const POUR: u32 = 15;

/// The rows of an offline report on a held-out split.
fn offline_rows(ctx: &RowContext<'_>, r: &OfflineReport) -> Vec<ScoreRow> {
    let pooled: &super::bootstrap::Statistic<'_> = &pooled_mean;
    let with_episodes = |id: &str, value: f64, per_episode: &[f64]| {
        let episodes = super::offline::episode_means(&[per_episode]).map(|e| vec![e]);
        ctx.row(id, value, episodes.as_deref().map(|e| (e, pooled)), None)
    };
    let v = &r.value_order;
    let mut rows = vec![ctx.row(
        "distance-reference",
        v.distance_tau(),
        None,
        Some(format!(
            "{} phases, {} pairs",
            v.distance_mean.len(),
            v.pairs
        )),
    )];
    rows.push(with_episodes(
        "offline-exact",
        r.reference_sequence.accuracy,
        &r.reference_sequence.accuracy_per_episode,
    ));
    let confusion = &r.reference_sequence.confusion;
    let (near, all) = confusion
        .iter()
        .enumerate()
        .fold((0u64, 0u64), |acc, (t, row)| {
            row.iter().enumerate().fold(acc, |(n, a), (p, &c)| {
                (n + if t.abs_diff(p) <= 1 { c } else { 0 }, a + c)
            })
        });
    #[expect(clippy::cast_precision_loss, reason = "frame counts far below 2^52")]
    let within = if all == 0 {
        f64::NAN
    } else {
        near as f64 / all as f64
    };
    rows.push(ctx.row("offline-within-one", within, None, None));
    rows.push(with_episodes("offline-voc", v.voc, &v.voc_per_episode));
    rows
}

/// How a row's embedder is named: a shipped model or a named run by its directory (found by
/// checkpoint digest, never by the spec's path), a supervised ceiling marked as one, a
/// built-in baseline by its spec, anything else by the last part of its spec. Escaped: a result
/// file's spec is the submitter's text.
pub fn display_name(
    spec: &str,
    kind: &str,
    checkpoint_sha256: Option<&str>,
    runs: &KnownRuns,
) -> String {
    let base = runs
        .find(checkpoint_sha256)
        .and_then(|dir| dir.file_name())
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| {
            spec.parse::<phasebench_eval::embedder::EmbedderSpec>()
                .map_or_else(|_| spec.to_string(), |s| s.label())
        });
    let base = phasebench_dataset::text::printable(&base).into_owned();
    match kind {
        "supervised" => format!("{base} (supervised ceiling, labels)"),
        "oracle" => format!("{base} (ground truth)"),
        _ => base,
    }
}

/// Builds the scorecard of what [`super::load`] read: the leaderboard's checks first, then
/// every claim on every complete row of a paper-protocol suite and on every offline report on a
/// held-out split.
pub fn build(loaded: &ResultSet, options: Options) -> Result<Scorecard, LeaderboardError> {
    build_with(loaded, &super::build_from(loaded, options)?, options)
}

/// [`build`] for a caller that already built the leaderboard of `loaded` with `options` (the
/// site): its checks passed, its tables are read, nothing is bootstrapped twice.
pub fn build_with(
    loaded: &ResultSet,
    board: &Leaderboard,
    options: Options,
) -> Result<Scorecard, LeaderboardError> {
    let mut rows = Vec::new();
    let mut left_out = Vec::new();
    for table in board.tables.iter().filter(|t| t.kind == "closed-loop") {
        let suite =
            Suite::built_in(&table.id).map_err(|e| LeaderboardError::Incomplete(e.to_string()))?;
        let protocol = match protocol(&suite) {
            Ok(p) => p,
            Err(why) => {
                left_out.push(format!("suite {}: {why}", table.id));
                continue;
            }
        };
        rows.extend(table_rows(loaded, table, protocol, options));
    }
    for (path, r) in &loaded.offline {
        if !HELD_OUT_SPLITS.contains(&r.split.as_str()) {
            left_out.push(format!(
                "{}: split {} is not held out (the scorecard reads {})",
                path.display(),
                phasebench_dataset::text::printable(&r.split),
                HELD_OUT_SPLITS.join(" and ")
            ));
            continue;
        }
        let spec = &r.embedder.name;
        let embedder = display_name(
            spec,
            &r.embedder.kind(),
            r.embedder.checkpoint_sha256.as_deref(),
            &loaded.runs,
        );
        let suite =
            phasebench_dataset::text::printable(&format!("offline {} {}", r.dataset, r.split))
                .into_owned();
        let ctx = RowContext {
            suite: &suite,
            embedder: &embedder,
            spec,
            options,
        };
        rows.extend(offline_rows(&ctx, r));
    }
    let order = |id: &str| CLAIMS.iter().position(|c| c.id == id).unwrap_or(usize::MAX);
    rows.sort_by(|a, b| {
        order(&a.id)
            .cmp(&order(&b.id))
            .then_with(|| a.suite.cmp(&b.suite))
            .then_with(|| a.embedder.cmp(&b.embedder))
            .then_with(|| a.spec.cmp(&b.spec))
    });
    Ok(Scorecard {
        format: SCORECARD_FORMAT.into(),
        options,
        rows,
        left_out,
    })
}

/// The rows of every embedder of one closed-loop table.
fn table_rows(
    loaded: &ResultSet,
    table: &Table,
    protocol: Protocol,
    options: Options,
) -> Vec<ScoreRow> {
    let mut rows = Vec::new();
    for row in &table.rows {
        let id = &row.embedder;
        let trials: Vec<&TrialRow> = loaded
            .trials
            .iter()
            .filter(|t| {
                t.suite_id == table.id
                    && t.embedder == id.spec
                    && t.checkpoint_sha256 == id.checkpoint_sha256
            })
            .collect();
        let embedder = display_name(
            &id.spec,
            &id.kind,
            id.checkpoint_sha256.as_deref(),
            &loaded.runs,
        );
        let ctx = RowContext {
            suite: &table.id,
            embedder: &embedder,
            spec: &id.spec,
            options,
        };
        rows.extend(closed_loop_rows(&ctx, protocol, &Trials::new(&trials)));
    }
    rows
}

/// A row's value and interval as `scorecard.md` and the site show them: the interval with
/// the value's decimals.
pub fn fmt_row_value(r: &ScoreRow) -> String {
    super::render::fmt_estimate(&super::Estimate {
        value: r.value,
        ci_low: r.ci_low,
        ci_high: r.ci_high,
        at: None,
    })
}

impl Scorecard {
    /// Markdown: per claim, its statement, measure and rule, then one line per embedder and
    /// suite.
    pub fn to_markdown(&self) -> String {
        let mut out = format!(
            "<!-- phasebench scorecard format {}; {:.0} % stratified bootstrap intervals, {} resamples, seed {}; measures and rules: docs/scorecard.md -->\n",
            self.format,
            self.options.confidence * 100.0,
            self.options.resamples,
            self.options.seed
        );
        for c in &CLAIMS {
            let rows: Vec<&ScoreRow> = self.rows.iter().filter(|r| r.id == c.id).collect();
            if rows.is_empty() {
                continue;
            }
            out += &format!(
                "\n## `{}`: {}\n\n{}. Paper: \"{}\". Measure `{}`; {}.\n\n",
                c.id,
                c.claim,
                c.section,
                c.paper,
                c.measure,
                c.rule.describe()
            );
            out += "| embedder | suite | value [95 % CI] | at | verdict |\n|---|---|---|---|---|\n";
            for r in rows {
                out += &format!(
                    "| {} | {} | {} | {} | {} |\n",
                    cell(&r.embedder),
                    cell(&r.suite),
                    fmt_row_value(r),
                    cell(r.at.as_deref().unwrap_or("")),
                    r.verdict.map_or("-", Verdict::as_str)
                );
            }
        }
        if !self.left_out.is_empty() {
            out += "\n## Left out\n\n";
            for l in &self.left_out {
                out += &format!("- {}\n", phasebench_dataset::text::printable(l));
            }
        }
        out
    }

    /// Writes `scorecard.json` and `scorecard.md` into `dir`, each through a temporary name.
    /// Refuses to replace them without `force`.
    pub fn write(&self, dir: &Path, force: bool) -> Result<Vec<PathBuf>, LeaderboardError> {
        let paths = ["scorecard.json", "scorecard.md"].map(|n| dir.join(n));
        prepare_outputs(dir, &paths, force)?;
        phasebench_dataset::fsutil::write_json_atomic(&paths[0], self)
            .map_err(|e| file_err(&paths[0], e))?;
        write_text(&paths[1], &self.to_markdown())?;
        Ok(paths.to_vec())
    }

    /// Reads a `scorecard.json`.
    pub fn read(path: &Path) -> Result<Self, LeaderboardError> {
        let text = std::fs::read_to_string(path).map_err(|e| file_err(path, e))?;
        let s: Self = serde_json::from_str(&text).map_err(|e| file_err(path, e))?;
        if s.format != SCORECARD_FORMAT {
            return Err(file_err(
                path,
                format!(
                    "scorecard format {} (this phasebench reads {SCORECARD_FORMAT})",
                    s.format
                ),
            ));
        }
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{Run, write_run};
    use super::*;

    fn options() -> Options {
        Options {
            resamples: 500,
            seed: 3,
            confidence: 0.95,
        }
    }

    /// The scorecard of one reduced counting-v2 run (4 trials per goal; goal index `g` asks
    /// for `g` objects), written through the results module as `eval run` writes it.
    fn card_of(error: &dyn Fn(usize, usize) -> i32) -> Scorecard {
        let dir = tempfile::tempdir().unwrap();
        write_run(
            dir.path(),
            &Run {
                suite_id: "counting-v2",
                embedder: "pixels",
                tasks_per_goal: 4,
                error,
            },
        );
        build(
            &super::super::load(&[dir.path().to_path_buf()]).unwrap(),
            options(),
        )
        .unwrap()
    }

    fn row<'a>(card: &'a Scorecard, id: &str) -> &'a ScoreRow {
        card.rows
            .iter()
            .find(|r| r.id == id)
            .unwrap_or_else(|| panic!("no {id} row"))
    }

    #[test]
    fn rules_judge_their_bounds_inclusively() {
        let at_most = Rule::AtMost {
            holds: 1.0,
            partly: 2.0,
        };
        assert_eq!(at_most.verdict(1.0, None), Some(Verdict::Holds));
        assert_eq!(at_most.verdict(1.000_001, None), Some(Verdict::Partly));
        assert_eq!(at_most.verdict(2.0, None), Some(Verdict::Partly));
        assert_eq!(at_most.verdict(2.5, None), Some(Verdict::DoesNotHold));
        assert_eq!(at_most.verdict(f64::NAN, None), None);
        let within = claim("counting-spread-peak").rule;
        assert_eq!(within.verdict(10.0, None), Some(Verdict::Holds));
        assert_eq!(within.verdict(14.0, None), Some(Verdict::Partly));
        assert_eq!(within.verdict(3.0, None), Some(Verdict::DoesNotHold));
        let falls = Rule::Falls { holds: -0.8 };
        assert_eq!(falls.verdict(-0.8, None), Some(Verdict::Holds));
        assert_eq!(falls.verdict(-0.3, None), Some(Verdict::Partly));
        assert_eq!(falls.verdict(0.0, None), Some(Verdict::DoesNotHold));
        let negative = Rule::Negative;
        assert_eq!(negative.verdict(-4.0, Some(-1.0)), Some(Verdict::Holds));
        assert_eq!(negative.verdict(-4.0, Some(0.0)), Some(Verdict::Partly));
        assert_eq!(negative.verdict(-4.0, None), Some(Verdict::Partly));
        assert_eq!(negative.verdict(0.0, Some(3.0)), Some(Verdict::DoesNotHold));
        assert_eq!(Rule::Ours.verdict(0.5, Some(0.6)), None);
        assert_eq!(
            serde_json::to_string(&Verdict::DoesNotHold).unwrap(),
            "\"does not hold\""
        );
    }

    #[test]
    fn the_counting_claims_on_rows_whose_verdicts_are_known() {
        // Holds: every trial exact, but at 12 objects two of four over-count by one (mean 0.5,
        // 2σ 1.0, the only spread: the peak is at 12, inside 10-13).
        let holds = card_of(&|g, j| i32::from(g == 12 && j < 2));
        let bias = row(&holds, "counting-bias");
        assert_eq!((bias.value, bias.at.as_deref()), (0.5, Some("n_goal 12")));
        assert_eq!(bias.verdict, Some(Verdict::Holds));
        // Resampling goal 12's four trials gives a mean of 0, 1/4, ..., 1.
        let (lo, hi) = (bias.ci_low.unwrap(), bias.ci_high.unwrap());
        assert!(
            (0.0..=0.5).contains(&lo) && (0.5..=1.0).contains(&hi),
            "[{lo}, {hi}]"
        );
        let peak = row(&holds, "counting-spread-peak");
        assert_eq!((peak.value, peak.verdict), (12.0, Some(Verdict::Holds)));
        let exact = row(&holds, "exact-success");
        assert!((exact.value - 62.0 / 64.0).abs() < 1e-12);
        assert_eq!(exact.verdict, None, "our numbers carry no verdict");
        assert_eq!(row(&holds, "within-one").value, 1.0);
        // The written rollouts fall from 1.0 to 0.5: the distance to go falls at every step.
        let distance = row(&holds, "distance-rollouts");
        assert_eq!(
            (distance.value, distance.verdict),
            (-1.0, Some(Verdict::Holds))
        );

        // At the boundary: every trial at 12 objects over-counts by one (mean exactly 1.0,
        // the bound, which holds), and there is no spread anywhere (no peak).
        let boundary = card_of(&|g, _| i32::from(g == 12));
        let bias = row(&boundary, "counting-bias");
        assert_eq!((bias.value, bias.verdict), (1.0, Some(Verdict::Holds)));
        assert_eq!((bias.ci_low, bias.ci_high), (Some(1.0), Some(1.0)));
        let peak = row(&boundary, "counting-spread-peak");
        assert!(peak.value.is_nan() && peak.verdict.is_none() && peak.ci_low.is_none());

        // Does not hold: at 5 objects every trial under-counts by three, and the spread peaks
        // at 3 objects (far from the clutter).
        let fails = card_of(&|g, j| match g {
            5 => -3,
            3 => [2, -2, 0, 0][j],
            _ => 0,
        });
        let bias = row(&fails, "counting-bias");
        assert_eq!((bias.value, bias.at.as_deref()), (3.0, Some("n_goal 5")));
        assert_eq!(bias.verdict, Some(Verdict::DoesNotHold));
        let peak = row(&fails, "counting-spread-peak");
        assert_eq!(
            (peak.value, peak.verdict),
            (3.0, Some(Verdict::DoesNotHold))
        );
        // Every row is named, sourced and in claim order.
        let order: Vec<&str> = fails.rows.iter().map(|r| r.id.as_str()).collect();
        assert_eq!(
            order,
            [
                "counting-bias",
                "counting-spread-peak",
                "distance-rollouts",
                "exact-success",
                "within-one"
            ]
        );
        assert!(
            fails
                .rows
                .iter()
                .all(|r| r.embedder == "pixels" && r.suite == "counting-v2")
        );
        assert!(
            fails
                .to_markdown()
                .contains("| pixels | counting-v2 | 3.000 [")
        );
    }

    #[test]
    fn rows_are_named_by_their_run_never_by_the_path_a_file_names() {
        let runs = KnownRuns::default();
        assert_eq!(
            display_name("tcn:/home/someone/runs/big-run@best", "tcn", None, &runs),
            "big-run"
        );
        assert_eq!(
            display_name("tcn:runs/sup", "supervised", Some("abc"), &runs),
            "sup (supervised ceiling, labels)"
        );
        assert_eq!(
            display_name("oracle", "oracle", None, &runs),
            "oracle (ground truth)"
        );
        assert_eq!(display_name("pixels:8", "pixels", None, &runs), "pixels:8");
        assert_eq!(
            display_name("external:x\u{1b}[2J", "external", None, &runs),
            "x\\u{1b}[2J"
        );
    }
}
