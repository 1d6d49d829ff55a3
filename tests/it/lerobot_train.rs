//! Training on LeRobot data (issue #51): `train --data lerobot:DIR` on an export and on a
//! hand-made dataset with an H.264 camera and no val split (the seeded rule), scored by `eval
//! offline` and `progress` on the run's own splits, the progress file checked against
//! `lerobot.frame_signals` v1 and the columns LeRobot's RA-BC reads; each bad input refused by
//! name.

use std::path::Path;
use std::process::{Command, Output};

use crate::lerobot::FRAME_SIGNALS_CHECK;
use crate::{fixture, python_pyarrow, text};

/// `phasebench` with its cache (decoded video frames) under `cache`.
fn run(cache: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_phasebench"))
        .args(args)
        .env("NO_COLOR", "1")
        .env("PHASEBENCH_CACHE", cache)
        .output()
        .expect("phasebench runs")
}

fn ok(o: &Output) {
    assert!(o.status.success(), "{}", text(o));
}

fn refused(o: &Output, needles: &[&str]) {
    assert!(!o.status.success(), "{}", text(o));
    for n in needles {
        assert!(text(o).contains(n), "no {n:?} in: {}", text(o));
    }
}

/// Trains the small network for two steps on `data` (`lerobot:DIR`) with `extra` options.
fn train(cache: &Path, data: &str, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["train", "--data", data];
    args.extend_from_slice(&crate::TINY_TRAINING);
    args.extend_from_slice(&["--out", out.to_str().unwrap()]);
    args.extend_from_slice(extra);
    run(cache, &args)
}

/// A frame_signals file's checks beside FRAME_SIGNALS_CHECK: the RA-BC columns LeRobot's
/// `RABCWeights` reads (`index`, `episode_index`, `progress_sparse`: numbers, NaN skipped),
/// equal to the progress signal, and the goal recorded.
fn check_progress(file: &Path, episodes: &[u64], progress: &str) {
    python_pyarrow(&format!(
        r#"
{FRAME_SIGNALS_CHECK}
t = pq.read_table({file:?})
meta = check(t)
assert meta["episode_indices"] == {episodes:?}, meta["episode_indices"]
d = meta["descriptors"]
assert {progress:?} in d and "progress_sparse" in d, d
for c in ["index", "episode_index"]:
    assert t.schema.field(c).type == pa.int64(), c
assert t.schema.field("progress_sparse").type == pa.float64()
assert t.column("progress_sparse").to_pylist() == t.column({progress:?}).to_pylist()
p = [x for x in t.column("progress_sparse").to_pylist() if not math.isnan(x)]
assert p and all(0.0 <= x <= 1.0 for x in p), p
prov = meta["provenance"]
if {progress:?} == "phasebench.progress":
    assert prov["progress"] == "toward-goal" and prov["goal"]["split"] == "train", prov
    assert prov["goal"]["scale"] > 0 and prov["goal"]["episodes"], prov
else:
    assert prov["progress"] == "hindsight" and "goal" not in prov, prov
"#,
        file = file.display().to_string(),
    ));
}

/// The run's `config.json`.
fn config(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap()).unwrap()
}

#[test]
fn an_export_trains_on_two_cameras_and_scores_on_its_own_splits() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let lr = tmp.path().join("lr");
    ok(&run(
        &cache,
        &[
            "dataset",
            "export",
            fixture().to_str().unwrap(),
            lr.to_str().unwrap(),
            "--format",
            "lerobot",
        ],
    ));
    let data = format!("lerobot:{}", lr.display());
    let r = tmp.path().join("run");
    let o = train(&cache, &data, &r, &["--cameras", "camera_3,camera_0"]);
    ok(&o);
    let c = config(&r);
    let rec = &c["lerobot"]["recorded"];
    assert_eq!(rec["rule"]["rule"], "dataset", "{c}");
    assert_eq!(
        rec["cameras"],
        serde_json::json!(["observation.images.camera_3", "observation.images.camera_0"])
    );
    assert_eq!(rec["train"], serde_json::json!([0, 1]));
    assert_eq!(rec["val"], serde_json::json!([2]));
    // Label-free validation: no accuracies, the ordering and the alignment columns present.
    let csv = std::fs::read_to_string(r.join("metrics.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let row: Vec<&str> = csv.lines().nth(2).unwrap().split(',').collect();
    let cell = |name: &str| row[header.iter().position(|h| *h == name).unwrap()];
    assert_eq!(cell("val_ref_accuracy"), "NaN", "{csv}");
    assert!(header.contains(&"val_alignment_tau"), "{csv}");
    assert!(r.join("checkpoints/best").exists() || r.join("checkpoints/best.mpk").exists());
    // Scored and its progress written on the export's own val split.
    let embedder = format!("tcn:{}", r.display());
    let off = tmp.path().join("offline");
    ok(&run(
        &cache,
        &[
            "eval",
            "offline",
            "--embedder",
            &embedder,
            "--data",
            &data,
            "--camera",
            "camera_3",
            "--split",
            "train",
            "--out",
            off.to_str().unwrap(),
        ],
    ));
    let signals = tmp.path().join("progress.parquet");
    let o = run(
        &cache,
        &[
            "progress",
            "--embedder",
            &embedder,
            "--data",
            &data,
            "--camera",
            "camera_3",
            "--split",
            "val",
            "--out",
            signals.to_str().unwrap(),
        ],
    );
    ok(&o);
    check_progress(&signals, &[2], "phasebench.progress");
    // Supervised objectives need the labels a LeRobot dataset does not have.
    let o = train(
        &cache,
        &data,
        &tmp.path().join("sup"),
        &["--objective", "phase-regression"],
    );
    refused(&o, &["phase labels"]);
}

/// Writes a LeRobot v3.0 dataset by hand (pyarrow and ffmpeg, none of phasebench's writer):
/// `episodes` episodes of `frames` frames at 10 fps, 32x32 px, camera `front` (H.264) in
/// which a bright square crosses the image as the episode goes on, and camera `wrist`
/// (H.264) whose episodes have 4 frames fewer than their `length`; `info.json` declares one
/// split, `train`, holding every episode (as LeRobot writes).
fn hand_made(root: &Path, episodes: usize, frames: usize) {
    python_pyarrow(&format!(
        r#"
import json, os, subprocess
import pyarrow as pa, pyarrow.parquet as pq
root, E, T, S, FPS = {root:?}, {episodes}, {frames}, 32, 10
def frame(e, t, cam):
    px = bytearray([40 + 10 * e, 60, 90 if cam == "front" else 30] * (S * S))
    x = int((S - 8) * t / (T - 1))
    for y in range(12, 20):
        for dx in range(8):
            i = 3 * (y * S + x + dx)
            px[i:i + 3] = bytes([250, 250, 250])
    return bytes(px)
LEN = {{"front": T, "wrist": T - 4}}
def encode(cam):
    d = os.path.join(root, "videos", "observation.images." + cam, "chunk-000")
    os.makedirs(d)
    raw = b"".join(frame(e, t, cam) for e in range(E) for t in range(LEN[cam]))
    subprocess.run(["ffmpeg", "-v", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{{S}}x{{S}}",
                    "-r", str(FPS), "-i", "-", "-c:v", "libx264", "-qp", "0", "-pix_fmt", "yuv444p",
                    "-g", "2", os.path.join(d, "file-000.mp4")], input=raw, check=True)
encode("front")
encode("wrist")
os.makedirs(os.path.join(root, "data/chunk-000"))
os.makedirs(os.path.join(root, "meta/episodes/chunk-000"))
n = E * T
pq.write_table(pa.table({{
    "timestamp": pa.array([t / FPS for e in range(E) for t in range(T)], pa.float32()),
    "frame_index": pa.array([t for e in range(E) for t in range(T)], pa.int64()),
    "episode_index": pa.array([e for e in range(E) for t in range(T)], pa.int64()),
    "index": pa.array(list(range(n)), pa.int64()),
    "task_index": pa.array([0] * n, pa.int64()),
}}), os.path.join(root, "data/chunk-000/file-000.parquet"))
cols = {{
    "episode_index": pa.array(list(range(E)), pa.int64()),
    "tasks": pa.array([["slide the square"]] * E, pa.list_(pa.string())),
    "length": pa.array([T] * E, pa.int64()),
    "dataset_from_index": pa.array([e * T for e in range(E)], pa.int64()),
    "dataset_to_index": pa.array([(e + 1) * T for e in range(E)], pa.int64()),
    "data/chunk_index": pa.array([0] * E, pa.int64()),
    "data/file_index": pa.array([0] * E, pa.int64()),
}}
for cam in ["front", "wrist"]:
    k = "videos/observation.images." + cam
    cols[k + "/chunk_index"] = pa.array([0] * E, pa.int64())
    cols[k + "/file_index"] = pa.array([0] * E, pa.int64())
    cols[k + "/from_timestamp"] = pa.array([e * LEN[cam] / FPS for e in range(E)], pa.float64())
    cols[k + "/to_timestamp"] = pa.array([(e + 1) * LEN[cam] / FPS for e in range(E)], pa.float64())
pq.write_table(pa.table(cols), os.path.join(root, "meta/episodes/chunk-000/file-000.parquet"))
pq.write_table(pa.table({{"task_index": pa.array([0], pa.int64()), "task": ["slide the square"]}}),
               os.path.join(root, "meta/tasks.parquet"))
video = {{"dtype": "video", "shape": [S, S, 3], "names": ["height", "width", "channels"],
         "info": {{"video.codec": "h264", "video.fps": FPS}}}}
scalar = lambda t: {{"dtype": t, "shape": [1], "names": None}}
info = {{
    "codebase_version": "v3.0", "robot_type": None, "fps": FPS,
    "total_episodes": E, "total_frames": n, "total_tasks": 1,
    "chunks_size": 1000, "data_files_size_in_mb": 100, "video_files_size_in_mb": 200,
    "data_path": "data/chunk-{{chunk_index:03d}}/file-{{file_index:03d}}.parquet",
    "video_path": "videos/{{video_key}}/chunk-{{chunk_index:03d}}/file-{{file_index:03d}}.mp4",
    "splits": {{"train": f"0:{{E}}"}},
    "features": {{
        "observation.images.front": video, "observation.images.wrist": video,
        "timestamp": scalar("float32"), "frame_index": scalar("int64"),
        "episode_index": scalar("int64"), "index": scalar("int64"), "task_index": scalar("int64"),
    }},
}}
json.dump(info, open(os.path.join(root, "meta/info.json"), "w"), indent=2)
"#,
        root = root.display().to_string(),
    ));
}

#[test]
fn a_hand_made_h264_dataset_trains_on_the_seeded_split_and_scores_on_it() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let lr = tmp.path().join("hand");
    hand_made(&lr, 20, 20);
    let data = format!("lerobot:{}", lr.display());
    let r = tmp.path().join("run");
    ok(&train(
        &cache,
        &data,
        &r,
        &["--cameras", "front", "--split-seed", "3"],
    ));
    let rec = config(&r)["lerobot"]["recorded"].clone();
    assert_eq!(
        rec["rule"],
        serde_json::json!({"rule": "seeded", "seed": 3})
    );
    let (train_eps, val_eps) = (
        rec["train"].as_array().unwrap(),
        rec["val"].as_array().unwrap(),
    );
    assert_eq!((train_eps.len(), val_eps.len()), (16, 2), "{rec}");
    // The video was decoded once, into the frame cache.
    let cached = std::fs::read_dir(cache.join("frames")).unwrap().count();
    assert_eq!(cached, 18, "one entry per episode read");
    // eval offline and progress take the same rule and seed: the held-out test episode.
    let embedder = format!("tcn:{}", r.display());
    let off = tmp.path().join("offline");
    let split_args = ["--camera", "front", "--split-seed", "3"];
    let mut args = vec![
        "eval",
        "offline",
        "--embedder",
        &embedder,
        "--data",
        &data,
        "--split",
        "val",
        "--out",
    ];
    args.push(off.to_str().unwrap());
    args.extend_from_slice(&split_args);
    ok(&run(&cache, &args));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(off.join("offline.json")).unwrap()).unwrap();
    assert_eq!(report["episodes"], 2);
    for (progress, name) in [
        ("toward-goal", "phasebench.progress"),
        ("hindsight", "phasebench.hindsight_progress"),
    ] {
        let signals = tmp.path().join(format!("{progress}.parquet"));
        let mut args = vec![
            "progress",
            "--embedder",
            &embedder,
            "--data",
            &data,
            "--split",
            "test",
            "--progress",
            progress,
            "--out",
        ];
        args.push(signals.to_str().unwrap());
        // No --split-seed: the run's own (3) is taken from its config.
        args.extend_from_slice(&["--camera", "front"]);
        ok(&run(&cache, &args));
        let all: Vec<u64> = (0..20).collect();
        let test: Vec<u64> = all
            .into_iter()
            .filter(|e| {
                !train_eps.contains(&serde_json::json!(e))
                    && !val_eps.contains(&serde_json::json!(e))
            })
            .collect();
        check_progress(&signals, &test, name);
    }
}

#[test]
fn each_bad_lerobot_input_is_refused_by_name() {
    let tmp = tempfile::tempdir().unwrap();
    let cache = tmp.path().join("cache");
    let lr = tmp.path().join("hand");
    hand_made(&lr, 20, 20);
    let data = format!("lerobot:{}", lr.display());
    let bad = |extra: &[&str], name: &str| train(&cache, &data, &tmp.path().join(name), extra);
    refused(
        &bad(&["--cameras", "side"], "side"),
        &["no camera \"side\"", "front", "wrist"],
    );
    refused(
        &bad(&["--cameras", "front", "--time-phases", "32"], "short"),
        &["episode", "20 frames, fewer than the 32 phases"],
    );
    refused(
        &bad(&["--cameras", "front,wrist"], "wrist"),
        &[
            "observation.images.wrist",
            "episode ",
            "ffmpeg gave 16 frames",
        ],
    );
    // A truncated video file.
    let cut = tmp.path().join("cut");
    crate::copy_dir(&lr, &cut);
    let mp4 = cut.join("videos/observation.images.front/chunk-000/file-000.mp4");
    let bytes = std::fs::read(&mp4).unwrap();
    std::fs::write(&mp4, &bytes[..bytes.len() / 3]).unwrap();
    let o = train(
        &tmp.path().join("cold"),
        &format!("lerobot:{}", cut.display()),
        &tmp.path().join("cut-run"),
        &["--cameras", "front"],
    );
    refused(
        &o,
        &[
            mp4.display().to_string().as_str(),
            "observation.images.front",
        ],
    );
    // A dataset of another codebase version.
    let old = tmp.path().join("old");
    crate::copy_dir(&lr, &old);
    let info_path = old.join("meta/info.json");
    let info = std::fs::read_to_string(&info_path).unwrap();
    std::fs::write(&info_path, info.replace("\"v3.0\"", "\"v2.1\"")).unwrap();
    let o = train(
        &cache,
        &format!("lerobot:{}", old.display()),
        &tmp.path().join("old-run"),
        &[],
    );
    refused(
        &o,
        &[
            info_path.display().to_string().as_str(),
            "codebase_version \"v2.1\"",
        ],
    );
}
