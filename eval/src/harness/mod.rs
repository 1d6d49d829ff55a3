//! The closed-loop harness: runs counting or pouring trials with any embedder and the
//! nearest-neighbour policy, many at once.
//!
//! Trials advance in lockstep rounds. In each round every trial in flight, in parallel on a
//! thread pool: builds its world (first round), or carries out the policy's last action
//! (physics, planning, driving), then drives to its next viewpoint. Then the shots of all of
//! them are rendered in one renderer submission and embedded in one batch, and each trial's
//! policy decides, on the mean embedding of its shots where it looks more than once per
//! decision ([`HarnessConfig::looks`]: the counting robot drives to that many viewpoints on
//! C's perimeter, the query-side counterpart of a reference averaged over demonstrations).
//! Each trial owns its world and random stream (from its seed), and embedders
//! embed each image independently of its batch, so a trial's record does not depend on what
//! ran beside it, on the number of threads or on the number of trials in flight. The records
//! it writes: `records`; the robots it drives: [`crate::robot::Robot`].

mod records;

use std::time::Instant;

use phasebench_datagen::WorldVersion;
use phasebench_datagen::appearance::Preset;
use phasebench_datagen::episode::{NUM_VIEWS, render_view, simulate};
use phasebench_datagen::render::{RenderError, RenderScene, Renderer, Shot};
use phasebench_dataset::{Camera, Task};
use rayon::prelude::*;

use crate::embedder::{EmbedError, Embedder, Observation};
use crate::policy::{Action, Decision, NnPolicy, PolicyError};
use crate::robot::{self, Robot};

pub use records::{
    Rollout, RolloutFrame, StageTimes, StepRecord, StopReason, TrialRecord, TrialSpec,
};

/// The robot's view in datagen's episodes (the last).
pub const ROBOT_VIEW: u16 = NUM_VIEWS - 1;

/// Errors of the harness (a trial's own planner failures are results, not errors).
#[derive(Debug, thiserror::Error)]
pub enum HarnessError {
    /// Rendering failed.
    #[error(transparent)]
    Render(#[from] RenderError),
    /// The embedder failed.
    #[error(transparent)]
    Embed(#[from] EmbedError),
    /// The embedder answered with the wrong number of values.
    #[error("the embedder returned {got} values for {images} images of width {dim}")]
    Shape {
        /// Values returned.
        got: usize,
        /// Images asked.
        images: usize,
        /// Its width.
        dim: usize,
    },
    /// A trial names a goal or reference that does not exist.
    #[error("trial {trial}: {source}")]
    Policy {
        /// The trial.
        trial: u64,
        /// What is wrong.
        source: PolicyError,
    },
    /// A trial names a reference sequence that was not built.
    #[error("trial {trial}: reference sequence {reference} of {available}")]
    Reference {
        /// The trial.
        trial: u64,
        /// Asked for.
        reference: usize,
        /// Built.
        available: usize,
    },
    /// The thread pool could not start.
    #[error("cannot start {threads} worker threads: {message}")]
    Threads {
        /// Threads asked for.
        threads: usize,
        /// Why.
        message: String,
    },
}

/// An embedded reference sequence: the robot-view frames of one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// Its episode seed.
    pub seed: u64,
    /// `[phases, dim]`.
    pub embeddings: Vec<f32>,
    /// Ground-truth count of each frame.
    pub counts: Vec<u32>,
}

/// Simulates, renders (robot view) and embeds one reference sequence per seed.
pub fn build_references(
    task: Task,
    seeds: &[u64],
    preset: Preset,
    resolution: u32,
    world_version: WorldVersion,
    renderer: &mut Renderer,
    embedder: &dyn Embedder,
) -> Result<Vec<Reference>, HarnessError> {
    let mut out = Vec::with_capacity(seeds.len());
    for &seed in seeds {
        let sim = simulate(task, 0, seed, preset, resolution, world_version);
        let images = render_view(&sim, renderer, ROBOT_VIEW)?;
        let counts: Vec<u32> = sim.phases.iter().map(|p| p.count).collect();
        let observations: Vec<Observation<'_>> = images
            .iter()
            .zip(&counts)
            .map(|(image, &count)| Observation { image, count })
            .collect();
        let embeddings = embed(embedder, &observations, resolution)?;
        out.push(Reference {
            seed,
            embeddings,
            counts,
        });
    }
    Ok(out)
}

/// References that each average `demonstrations` of `references`: reference `r` becomes the
/// per-phase mean embedding of references `r, r + 1, ...` (wrapping around), with `r`'s seed
/// and counts (a phase's count is the protocol's, the same in every episode). One
/// demonstration returns the references as they are. The offline counterpart is
/// [`phasebench_metrics::mean_reference_nn`].
///
/// # Panics
/// If `demonstrations` is 0 or more than `references.len()`, or the references differ in shape
/// (a suite checks both when it is parsed and builds them alike).
pub fn mean_references(references: Vec<Reference>, demonstrations: usize) -> Vec<Reference> {
    assert!(
        (1..=references.len()).contains(&demonstrations),
        "{demonstrations} demonstrations of {} references",
        references.len()
    );
    if demonstrations == 1 {
        return references;
    }
    (0..references.len())
        .map(|r| {
            let mean = phasebench_metrics::mean_of(
                (0..demonstrations)
                    .map(|d| references[(r + d) % references.len()].embeddings.as_slice()),
            );
            Reference {
                seed: references[r].seed,
                embeddings: mean,
                counts: references[r].counts.clone(),
            }
        })
        .collect()
}

fn embed(
    embedder: &dyn Embedder,
    observations: &[Observation<'_>],
    resolution: u32,
) -> Result<Vec<f32>, HarnessError> {
    let values = embedder.embed_observations(observations, [resolution, resolution])?;
    if values.len() != observations.len() * embedder.dim() {
        return Err(HarnessError::Shape {
            got: values.len(),
            images: observations.len(),
            dim: embedder.dim(),
        });
    }
    Ok(values)
}

/// How to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HarnessConfig {
    /// Counting or pouring.
    pub task: Task,
    /// Square image side the robot's camera renders.
    pub resolution: u32,
    /// The world version the trials simulate.
    pub world_version: WorldVersion,
    /// Most policy steps (images) per trial.
    pub step_cap: u32,
    /// Trials in flight at once (the embedding and render batch).
    pub concurrency: usize,
    /// Worker threads for physics and planning.
    pub threads: usize,
    /// Keep every step's image, camera and scene for a rollout log (of a step's first look).
    pub keep_rollouts: bool,
    /// Viewpoints the robot looks from before each decision (at least 1): the policy decides
    /// on the mean of their embeddings ([`phasebench_metrics::mean_of`]).
    pub looks: u32,
}

/// A trial in progress: its robot, policy and what it has recorded so far.
struct RunningTrial {
    spec: TrialSpec,
    policy: NnPolicy,
    robot: Option<Box<dyn Robot>>,
    next: Option<Action>,
    /// The shots of the next decision: one per look.
    pending: Vec<(RenderScene, Camera)>,
    steps: Vec<StepRecord>,
    stop: Option<(StopReason, Option<String>)>,
    times: StageTimes,
    rollout: Option<Rollout>,
}

impl RunningTrial {
    /// Builds the world, or carries out the last action; then takes the next viewpoint.
    fn advance(&mut self, config: &HarnessConfig) {
        let t0 = Instant::now();
        let Some(robot) = &mut self.robot else {
            self.robot = Some(robot::build(
                config.task,
                self.spec.start(),
                config.resolution,
                config.world_version,
            ));
            self.times.setup_s += t0.elapsed().as_secs_f64();
            self.observe(Instant::now(), config.looks);
            return;
        };
        if let Some(action) = self.next.take() {
            let last = self.steps.last_mut().expect("acts after a step");
            match robot.act(action) {
                Ok(name) => last.action = name.to_string(),
                Err(failure) => {
                    last.action = format!("{}_failed", action_name(action));
                    self.stop = Some((StopReason::PlannerFailure, Some(failure.0)));
                }
            }
        }
        if self.stop.is_none() {
            self.observe(t0, config.looks);
        }
    }

    fn robot(&self) -> &dyn Robot {
        self.robot.as_deref().expect("built")
    }

    /// Takes `looks` shots (a failure to reach a viewpoint stops the trial, the shots taken
    /// discarded).
    fn observe(&mut self, t0: Instant, looks: u32) {
        let robot = self.robot.as_mut().expect("built");
        for _ in 0..looks.max(1) {
            match robot.observe() {
                Ok(shot) => self.pending.push(shot),
                Err(failure) => {
                    self.pending.clear();
                    self.stop = Some((StopReason::PlannerFailure, Some(failure.0)));
                    break;
                }
            }
        }
        self.times.act_s += t0.elapsed().as_secs_f64();
    }

    fn decide(&mut self, decision: Decision, cap: u32, image: Vec<u8>) {
        let step = u16::try_from(self.steps.len()).unwrap_or(u16::MAX);
        let (_, camera) = self.pending.drain(..).next().expect("a shot was taken");
        if let Some(rollout) = &mut self.rollout {
            let robot = self.robot.as_deref().expect("built");
            rollout.frames.push(RolloutFrame {
                image,
                camera,
                scene: robot.scene(step),
                driven: robot.driven(),
            });
        }
        self.steps.push(StepRecord {
            count: self.robot().count(),
            nearest: u16::try_from(decision.nearest).expect("16 phases"),
            distance_to_goal: decision.distance_to_goal,
            action: "none".into(),
            robot: self.robot().position(),
        });
        if decision.action == Action::Stop {
            self.steps.last_mut().expect("pushed").action = "stop".into();
            self.stop = Some((StopReason::Goal, None));
        } else if self.steps.len() >= cap as usize {
            self.stop = Some((StopReason::Cap, None));
        } else {
            self.next = Some(decision.action);
        }
    }

    fn finish(mut self) -> (TrialRecord, Option<Rollout>) {
        let summary = self.robot().summary();
        // Planning is part of acting; the record keeps the two apart.
        self.times.plan_s = summary.plan_s;
        self.times.act_s = (self.times.act_s - summary.plan_s).max(0.0);
        let (stop, failure) = self.stop.clone().expect("finished");
        let final_count = self.robot().count();
        let record = TrialRecord {
            spec: self.spec,
            initial_count: summary.initial_count,
            final_count,
            steps: self.steps,
            path_length_m: summary.path_length_m,
            planner_retries: summary.planner_retries,
            stop,
            failure,
            roll: summary.roll,
            times: self.times,
        };
        (record, self.rollout)
    }
}

fn action_name(action: Action) -> &'static str {
    match action {
        Action::Forward => "forward",
        Action::Back => "back",
        Action::Stop => "stop",
    }
}

/// Runs `specs` against `references` with `embedder`; calls `on_done` as each trial ends (in
/// the order they end) and returns the records in the order of `specs`.
pub fn run(
    specs: &[TrialSpec],
    references: &[Reference],
    embedder: &dyn Embedder,
    renderer: &mut Renderer,
    config: HarnessConfig,
    on_done: &mut dyn FnMut(&TrialRecord, Option<Rollout>),
) -> Result<Vec<TrialRecord>, HarnessError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(config.threads.max(1))
        .build()
        .map_err(|e| HarnessError::Threads {
            threads: config.threads,
            message: e.to_string(),
        })?;
    let mut queue = specs.iter().enumerate();
    let mut active: Vec<(usize, RunningTrial)> = Vec::new();
    let mut records: Vec<Option<TrialRecord>> = vec![None; specs.len()];
    let dim = embedder.dim();
    loop {
        while active.len() < config.concurrency.max(1) {
            let Some((i, spec)) = queue.next() else { break };
            let reference = references
                .get(spec.reference)
                .ok_or(HarnessError::Reference {
                    trial: spec.index,
                    reference: spec.reference,
                    available: references.len(),
                })?;
            let policy = NnPolicy::new(reference.embeddings.clone(), dim, spec.goal_phase.into())
                .map_err(|source| HarnessError::Policy {
                trial: spec.index,
                source,
            })?;
            active.push((
                i,
                RunningTrial {
                    spec: *spec,
                    policy,
                    robot: None,
                    next: None,
                    pending: Vec::new(),
                    steps: Vec::new(),
                    stop: None,
                    times: StageTimes::default(),
                    rollout: config.keep_rollouts.then(|| Rollout { frames: Vec::new() }),
                },
            ));
        }
        if active.is_empty() {
            break;
        }
        pool.install(|| {
            active.par_iter_mut().for_each(|(_, a)| a.advance(&config));
        });
        round(&mut active, embedder, renderer, config)?;
        let (done, running): (Vec<_>, Vec<_>) =
            active.into_iter().partition(|(_, a)| a.stop.is_some());
        active = running;
        for (i, a) in done {
            let (record, rollout) = a.finish();
            on_done(&record, rollout);
            records[i] = Some(record);
        }
    }
    Ok(records
        .into_iter()
        .map(|r| r.expect("every trial ran"))
        .collect())
}

/// Renders and embeds the shots of every trial that took one, and lets each policy decide.
#[expect(clippy::cast_precision_loss, reason = "batch sizes are far below 2^52")]
fn round(
    active: &mut [(usize, RunningTrial)],
    embedder: &dyn Embedder,
    renderer: &mut Renderer,
    config: HarnessConfig,
) -> Result<(), HarnessError> {
    let waiting: Vec<usize> = (0..active.len())
        .filter(|&i| !active[i].1.pending.is_empty())
        .collect();
    if waiting.is_empty() {
        return Ok(());
    }
    let t0 = Instant::now();
    let shots: Vec<Shot<'_>> = waiting
        .iter()
        .flat_map(|&i| {
            active[i]
                .1
                .pending
                .iter()
                .map(|(scene, camera)| Shot { scene, camera })
        })
        .collect();
    let looks: Vec<usize> = waiting.iter().map(|&i| active[i].1.pending.len()).collect();
    let images = renderer.render_independent(&shots)?;
    let render_s = t0.elapsed().as_secs_f64() / waiting.len() as f64;
    let t1 = Instant::now();
    let observations: Vec<Observation<'_>> = waiting
        .iter()
        .zip(&looks)
        .flat_map(|(&i, &n)| std::iter::repeat_n(active[i].1.robot().count(), n))
        .zip(&images)
        .map(|(count, image)| Observation { image, count })
        .collect();
    let embeddings = embed(embedder, &observations, config.resolution)?;
    let embed_s = t1.elapsed().as_secs_f64() / waiting.len() as f64;
    let dim = embedder.dim();
    let mut images = images.into_iter();
    let mut rows = embeddings.chunks(dim);
    for (&i, &n) in waiting.iter().zip(&looks) {
        let a = &mut active[i].1;
        a.times.render_s += render_s;
        a.times.embed_s += embed_s;
        let query = phasebench_metrics::mean_of(rows.by_ref().take(n));
        let decision = a.policy.decide(&query);
        let first = images.next().expect("one image per shot");
        images.by_ref().take(n - 1).for_each(drop);
        let image = if config.keep_rollouts {
            first
        } else {
            Vec::new()
        };
        a.decide(decision, config.step_cap, image);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use phasebench_dataset::seed::benchmark_seed;

    use super::*;
    use crate::embedder::{Oracle, Pixels};

    fn specs(goals_and_starts: &[(u16, u32, u32)]) -> Vec<TrialSpec> {
        goals_and_starts
            .iter()
            .enumerate()
            .map(|(i, &(goal_phase, goal_count, initial_count))| TrialSpec {
                index: i as u64,
                seed: benchmark_seed(5, i as u64),
                goal_phase,
                goal_count,
                initial_count,
                reference: i % 2,
                preset: Preset::Train,
                roll: None,
            })
            .collect()
    }

    fn config(task: Task, concurrency: usize) -> HarnessConfig {
        HarnessConfig {
            task,
            resolution: 32,
            world_version: WorldVersion::V3,
            step_cap: 12,
            concurrency,
            threads: 2,
            keep_rollouts: false,
            looks: 1,
        }
    }

    #[test]
    fn mean_references_average_round_robin() {
        // Three references of two phases, one-wide: reference r embeds phase p at 10 r + p.
        let refs: Vec<Reference> = (0..3u64)
            .map(|r| Reference {
                seed: 100 + r,
                #[expect(clippy::cast_precision_loss, reason = "tiny")]
                embeddings: vec![10.0 * r as f32, 10.0 * r as f32 + 1.0],
                counts: vec![1, 0],
            })
            .collect();
        let one = mean_references(refs.clone(), 1);
        assert_eq!(
            one.iter().map(|r| r.embeddings.clone()).collect::<Vec<_>>(),
            [[0.0, 1.0], [10.0, 11.0], [20.0, 21.0]]
        );
        let two = mean_references(refs.clone(), 2);
        // 0: mean of 0 and 1; 1: of 1 and 2; 2: of 2 and 0 (wrapping); seeds stay their own.
        assert_eq!(
            two.iter().map(|r| r.embeddings.clone()).collect::<Vec<_>>(),
            [[5.0, 6.0], [15.0, 16.0], [10.0, 11.0]]
        );
        assert_eq!(
            two.iter().map(|r| r.seed).collect::<Vec<_>>(),
            [100, 101, 102]
        );
        let all = mean_references(refs, 3);
        assert!(all.iter().all(|r| r.embeddings == [10.0, 11.0]));
    }

    fn without_times(mut records: Vec<TrialRecord>) -> Vec<TrialRecord> {
        for r in &mut records {
            r.times = StageTimes::default();
        }
        records
    }

    /// Two counting reference sequences of 32 px, embedded by the oracle.
    fn oracle_counting_references(renderer: &mut Renderer) -> Vec<Reference> {
        let seeds = [benchmark_seed(5, 1 << 62), benchmark_seed(5, (1 << 62) + 1)];
        build_references(
            Task::Counting,
            &seeds,
            Preset::Train,
            32,
            WorldVersion::V3,
            renderer,
            &Oracle,
        )
        .unwrap()
    }

    #[test]
    fn the_oracle_cleans_and_spreads_to_the_exact_count_whatever_runs_beside_it() {
        let mut renderer = Renderer::new(32, 32, 4).expect("an adapter (llvmpipe on CPU machines)");
        let refs = oracle_counting_references(&mut renderer);
        assert_eq!(refs[0].counts, (0..16).rev().collect::<Vec<u32>>());
        // (goal phase, n_goal, n_init): clean 4 -> 2, spread 1 -> 3, clean everything.
        let specs = specs(&[(13, 2, 4), (12, 3, 1), (15, 0, 2)]);
        let mut ended = 0;
        let records = run(
            &specs,
            &refs,
            &Oracle,
            &mut renderer,
            config(Task::Counting, 3),
            &mut |_, _| ended += 1,
        )
        .unwrap();
        assert_eq!(ended, 3);
        for r in &records {
            assert_eq!(r.stop, StopReason::Goal, "{r:?}");
            assert_eq!(r.final_count, r.spec.goal_count, "{r:?}");
            let moves = r.initial_count.abs_diff(r.spec.goal_count) as usize;
            assert_eq!(r.steps.len(), moves + 1, "{r:?}");
            assert!(r.path_length_m > 0.0);
        }
        assert_eq!(records[0].steps[0].action, "remove");
        assert_eq!(records[1].steps[0].action, "spread");
        assert_eq!(records[2].steps.last().unwrap().action, "stop");
        // One at a time, the same records.
        let alone = run(
            &specs,
            &refs,
            &Oracle,
            &mut renderer,
            config(Task::Counting, 1),
            &mut |_, _| {},
        )
        .unwrap();
        assert_eq!(without_times(alone), without_times(records));
    }

    /// Three looks per decision: the robot drives to three viewpoints before each, and the
    /// records do not depend on how many trials run at once.
    #[test]
    fn several_looks_per_decision_drive_to_each_viewpoint() {
        let mut renderer = Renderer::new(32, 32, 4).expect("an adapter (llvmpipe on CPU machines)");
        let refs = oracle_counting_references(&mut renderer);
        let specs = specs(&[(13, 2, 4), (12, 3, 1)]);
        let mut go = |looks, concurrency| {
            let config = HarnessConfig {
                looks,
                ..config(Task::Counting, concurrency)
            };
            run(
                &specs,
                &refs,
                &Oracle,
                &mut renderer,
                config,
                &mut |_, _| {},
            )
            .unwrap()
        };
        let (one, three) = (go(1, 2), go(3, 2));
        for (a, b) in one.iter().zip(&three) {
            assert_eq!(b.final_count, b.spec.goal_count, "{b:?}");
            assert_eq!(
                a.steps.len(),
                b.steps.len(),
                "the oracle's decisions do not change"
            );
            assert!(b.path_length_m > a.path_length_m, "{a:?} {b:?}");
        }
        assert_eq!(without_times(go(3, 1)), without_times(three));
    }

    #[test]
    fn pixels_runs_are_reproducible_across_batching_in_pouring() {
        let mut renderer = Renderer::new(32, 32, 4).expect("an adapter (llvmpipe on CPU machines)");
        let seeds = [benchmark_seed(6, 1 << 62), benchmark_seed(6, (1 << 62) + 1)];
        let pixels = Pixels { side: 8 };
        let refs = build_references(
            Task::Pouring,
            &seeds,
            Preset::Train,
            32,
            WorldVersion::V3,
            &mut renderer,
            &pixels,
        )
        .unwrap();
        let specs = specs(&[(2, 46, 100), (4, 92, 10), (1, 23, 0)]);
        let a = run(
            &specs,
            &refs,
            &pixels,
            &mut renderer,
            config(Task::Pouring, 3),
            &mut |_, _| {},
        )
        .unwrap();
        let b = run(
            &specs,
            &refs,
            &pixels,
            &mut renderer,
            config(Task::Pouring, 1),
            &mut |_, _| {},
        )
        .unwrap();
        assert_eq!(without_times(a), without_times(b));
        // And the oracle pours to within one pour of every goal.
        let refs = build_references(
            Task::Pouring,
            &seeds,
            Preset::Train,
            32,
            WorldVersion::V3,
            &mut renderer,
            &Oracle,
        )
        .unwrap();
        let records = run(
            &specs,
            &refs,
            &Oracle,
            &mut renderer,
            config(Task::Pouring, 3),
            &mut |_, _| {},
        )
        .unwrap();
        for r in &records {
            assert_eq!(r.stop, StopReason::Goal, "{r:?}");
            assert!(r.final_count.abs_diff(r.spec.goal_count) <= 15, "{r:?}");
        }
    }
}
