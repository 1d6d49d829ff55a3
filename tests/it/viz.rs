//! `phasebench viz` (issue #5): dataset episodes and MCAP logs become `.rrd` recordings that
//! rerun's own decoder reads back with the expected entities.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::LogMsg;

use crate::{phasebench, text};

/// Entity path -> archetypes logged on it, read back with rerun's decoder.
fn entities(rrd: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let file = std::io::BufReader::new(std::fs::File::open(rrd).unwrap());
    let mut out: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for msg in DecoderApp::decode_eager(file).expect("an .rrd rerun decodes") {
        if let LogMsg::ArrowMsg(_, arrow) = msg.expect("every message decodes") {
            let chunk = rerun::log::Chunk::from_arrow_msg(&arrow).unwrap();
            let path = chunk.entity_path().to_string();
            let set = out
                .entry(path.trim_start_matches('/').to_string())
                .or_default();
            for d in chunk.component_descriptors() {
                if let Some(a) = d.archetype {
                    set.insert(a.short_name().to_string());
                }
            }
        }
    }
    out
}

fn generate(task: &str, out: &Path) {
    let o = out.to_str().unwrap();
    let run = phasebench(&[
        "datagen",
        "--task",
        task,
        "--episodes",
        "2",
        "--resolution",
        "24",
        "--seed",
        "3",
        "--val-fraction",
        "0.5",
        "--out",
        o,
    ]);
    assert!(run.status.success(), "{}", text(&run));
}

fn has(e: &BTreeMap<String, BTreeSet<String>>, path: &str, archetype: &str) {
    assert!(
        e.get(path).is_some_and(|s| s.contains(archetype)),
        "{path} lacks {archetype}: {:#?}",
        e.keys().collect::<Vec<_>>()
    );
}

#[test]
#[expect(
    clippy::cast_possible_wrap,
    clippy::cast_precision_loss,
    clippy::too_many_lines,
    reason = "one scenario per sink (dataset, log, rollout); step indices are tiny"
)]
fn viz_writes_recordings_rerun_reads_back() {
    let dir = tempfile::tempdir().unwrap();
    let counting = dir.path().join("counting");
    let pouring = dir.path().join("pouring");
    generate("counting", &counting);
    generate("pouring", &pouring);

    // Two dataset episodes side by side.
    let rrd = dir.path().join("counting.rrd");
    let run = phasebench(&[
        "viz",
        counting.to_str().unwrap(),
        "--episode",
        "0",
        "--episode",
        "1",
        "--out",
        rrd.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", text(&run));
    let e = entities(&rrd);
    for ep in ["episodes/episode_000000", "episodes/episode_000001"] {
        for view in 0..4 {
            let cam = format!("{ep}/world/cameras/view_{view}");
            has(&e, &cam, "Pinhole");
            has(&e, &cam, "EncodedImage");
            has(&e, &cam, "Transform3D");
        }
        has(&e, &format!("{ep}/ground_truth/count"), "Scalars");
        has(&e, &format!("{ep}/world/area"), "LineStrips3D");
        has(&e, &format!("{ep}/world/storage"), "Boxes3D");
        has(&e, &format!("{ep}/world/objects/boxes"), "Boxes3D");
        has(&e, &format!("{ep}/world/objects/spheres"), "Ellipsoids3D");
        has(&e, &format!("{ep}/world/objects/capsules"), "Capsules3D");
        has(&e, &format!("{ep}/world/objects/cylinders"), "Cylinders3D");
        has(&e, &format!("{ep}/world/robot_base"), "Arrows3D");
    }
    assert!(!dir.path().join("counting.rrd.partial").exists());

    // An MCAP log alone (no dataset around it), pouring.
    let log = std::fs::read_dir(pouring.join("episodes/train"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let rrd = dir.path().join("pouring.rrd");
    let run = phasebench(&["viz", log.to_str().unwrap(), "--out", rrd.to_str().unwrap()]);
    assert!(run.status.success(), "{}", text(&run));
    let e = entities(&rrd);
    let ep = e
        .keys()
        .find_map(|k| {
            k.strip_prefix("episodes/")
                .and_then(|r| r.split('/').next())
        })
        .expect("an episode entity")
        .to_string();
    let root = format!("episodes/{ep}");
    has(&e, &format!("{root}/world/cameras/view_0"), "Pinhole");
    has(&e, &format!("{root}/world/cameras/view_3"), "EncodedImage");
    has(&e, &format!("{root}/world/particles"), "Points3D");
    has(&e, &format!("{root}/world/cup"), "LineStrips3D");
    has(&e, &format!("{root}/ground_truth/count"), "Scalars");

    // Closed-loop rollouts log through the same code, on the robot_step timeline.
    let episode = phasebench_viz::EpisodeView::from_dataset(&counting, 0).unwrap();
    let rollout = dir.path().join("rollout.rrd");
    let recorder = phasebench_viz::Recorder::new(
        "phasebench-test",
        &phasebench_viz::Sink::File(rollout.clone()),
    )
    .unwrap();
    let mut path = Vec::new();
    for (step, phase) in episode.phases.iter().take(3).enumerate() {
        let position = [0.1 * step as f32, 1.2, 0.0];
        path.push(position);
        let shot = phase.shots.iter().find(|s| s.view == 3).cloned();
        recorder
            .log_rollout_step(
                "test",
                &phasebench_viz::RolloutStep {
                    step: step as i64,
                    robot_position: position,
                    action: "next".into(),
                    nn_index: step,
                    distance_to_goal: 3.0 - step as f32,
                    shot,
                    scene: phase.scene.clone(),
                },
                &path,
            )
            .unwrap();
    }
    recorder.finish().unwrap();
    let e = entities(&rollout);
    has(&e, "rollouts/test/world/robot", "Points3D");
    has(&e, "rollouts/test/world/robot_path", "LineStrips3D");
    has(&e, "rollouts/test/world/cameras/robot", "Pinhole");
    has(&e, "rollouts/test/world/objects/boxes", "Boxes3D");
    has(&e, "rollouts/test/policy/nn_index", "Scalars");
    has(&e, "rollouts/test/policy/distance_to_goal", "Scalars");
    has(&e, "rollouts/test/policy/action", "TextLog");

    // An existing recording is kept without --force; a missing source is named.
    let again = phasebench(&["viz", log.to_str().unwrap(), "--out", rrd.to_str().unwrap()]);
    assert!(
        !again.status.success() && text(&again).contains("--force"),
        "{}",
        text(&again)
    );
    let missing = phasebench(&[
        "viz",
        "/nonexistent/episode.mcap",
        "--out",
        dir.path().join("x.rrd").to_str().unwrap(),
    ]);
    assert!(
        !missing.status.success() && text(&missing).contains("/nonexistent/episode.mcap"),
        "{}",
        text(&missing)
    );
}

/// The typed scene records round-trip: what the simulator recorded is what the log holds and
/// what viz reads back (issue #10).
#[test]
fn scene_records_round_trip_from_the_simulator_through_mcap_to_viz() {
    let dir = tempfile::tempdir().unwrap();
    let counting = dir.path().join("counting");
    generate("counting", &counting);
    let config: phasebench_datagen::generate::GenConfig = serde_json::from_value(
        phasebench_dataset::Dataset::open(&counting)
            .unwrap()
            .info()
            .generator
            .config
            .clone(),
    )
    .unwrap();
    for id in [0, 1] {
        let (_, preset) = config.assignment(id);
        let sim = phasebench_datagen::episode::simulate(
            config.task,
            id,
            config.episode_seed(id),
            preset,
            config.resolution,
            config.world_version,
        );
        let view = phasebench_viz::EpisodeView::from_dataset(&counting, id).unwrap();
        assert_eq!(view.phases.len(), sim.phases.len());
        for (read, simulated) in view.phases.iter().zip(&sim.phases) {
            assert_eq!(read.scene.as_ref(), Some(&simulated.scene), "episode {id}");
        }
    }
}

/// The procedural fixture's flat discs and squares are drawn too (issue #10: viz drew none).
#[test]
fn viz_draws_the_fixture_objects() {
    let dir = tempfile::tempdir().unwrap();
    let rrd = dir.path().join("fixture.rrd");
    let run = phasebench(&[
        "viz",
        crate::fixture().to_str().unwrap(),
        "--episode",
        "2",
        "--out",
        rrd.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", text(&run));
    let e = entities(&rrd);
    has(&e, "episodes/episode_000002/world/objects/boxes", "Boxes3D");
    has(
        &e,
        "episodes/episode_000002/world/objects/cylinders",
        "Cylinders3D",
    );
    has(&e, "episodes/episode_000002/world/area", "LineStrips3D");
}

#[test]
fn viz_plots_progress_signals_beside_the_cameras() {
    let dir = tempfile::tempdir().unwrap();
    let signals = dir.path().join("signals.parquet");
    let fixture = crate::fixture();
    let run = phasebench(&[
        "progress",
        "--embedder",
        "pixels",
        "--data",
        fixture.to_str().unwrap(),
        "--split",
        "val",
        "--out",
        signals.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", text(&run));
    let rrd = dir.path().join("signals.rrd");
    let args = |episode: &str| {
        phasebench(&[
            "viz",
            fixture.to_str().unwrap(),
            "--episode",
            episode,
            "--signals",
            signals.to_str().unwrap(),
            "--out",
            rrd.to_str().unwrap(),
            "--force",
        ])
    };
    let run = args("2");
    assert!(run.status.success(), "{}", text(&run));
    let e = entities(&rrd);
    has(
        &e,
        "episodes/episode_000002/signals/phasebench.progress",
        "Scalars",
    );
    has(
        &e,
        "episodes/episode_000002/world/cameras/view_3",
        "Pinhole",
    );
    // An episode the file has no signals for is refused, not shown without them.
    let run = args("0");
    assert!(!run.status.success());
    assert!(
        text(&run).contains("no signals for episode 0"),
        "{}",
        text(&run)
    );
}
