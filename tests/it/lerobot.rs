//! LeRobot interop (issue #25): `dataset export --format lerobot` writes the v3.0 layout that
//! LeRobot reads (checked here with pyarrow; `lab/interop/lerobot.sh` loads it with
//! LeRobot itself), and `eval offline --data lerobot:DIR` scores an export exactly as the native
//! dataset on the metrics that need no labels.

use std::path::Path;

use crate::{fixture, phasebench, python_pyarrow, text};

fn export(data: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut args = vec![
        "dataset",
        "export",
        data.to_str().unwrap(),
        out.to_str().unwrap(),
        "--format",
        "lerobot",
    ];
    args.extend_from_slice(extra);
    phasebench(&args)
}

/// The `offline.json` an `eval offline --out OUT` wrote.
fn report(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("offline.json")).unwrap()).unwrap()
}

/// Scores the LeRobot dataset at `dir` with `pixels` (and `extra` options) into `out`, asserting
/// that it succeeds, and returns the report.
fn score_pixels(dir: &Path, extra: &[&str], out: &Path) -> serde_json::Value {
    let data = format!("lerobot:{}", dir.display());
    let mut args = vec![
        "eval",
        "offline",
        "--data",
        &data,
        "--embedder",
        "pixels",
        "--out",
    ];
    args.push(out.to_str().unwrap());
    args.extend_from_slice(extra);
    let o = phasebench(&args);
    assert!(o.status.success(), "{}", text(&o));
    report(out)
}

#[test]
fn an_export_has_lerobots_v3_layout_and_every_frame_phase_and_pixel_comes_back() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("lr");
    let o = export(&fixture(), &out, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(t.contains("3 episodes, 48 frames"), "{t}");
    assert!(
        t.contains("split train: episodes 0:2") && t.contains("split val: episodes 2:3"),
        "{t}"
    );
    // The layout as LeRobot's loaders read it, and every frame against the phasebench shards.
    let script = format!(
        r#"
import glob, json, os
import pyarrow.parquet as pq
root, src = {root:?}, {src:?}
info = json.load(open(f"{{root}}/meta/info.json"))
assert info["codebase_version"] == "v3.0", info
assert info["fps"] == 1 and info["total_episodes"] == 3 and info["total_frames"] == 48, info
assert info["data_path"] == "data/chunk-{{chunk_index:03d}}/file-{{file_index:03d}}.parquet"
assert info["video_path"] is None and info["splits"] == {{"train": "0:2", "val": "2:3"}}, info
cams = [f"observation.images.camera_{{v}}" for v in range(4)]
for c in cams:
    f = info["features"][c]
    assert f["dtype"] == "image" and f["shape"] == [32, 32, 3], f
for k in ["timestamp", "frame_index", "episode_index", "index", "task_index", "phase", "count"]:
    assert info["features"][k]["shape"] == [1], k
data = pq.read_table(glob.glob(f"{{root}}/data/chunk-000/file-*.parquet")).to_pylist()
assert len(data) == 48
assert [r["index"] for r in data] == list(range(48))
tasks = pq.read_table(f"{{root}}/meta/tasks.parquet")
pandas = json.loads(tasks.schema.metadata[b"pandas"])
assert pandas["index_columns"] == ["task"], pandas
assert tasks.column("task_index").to_pylist() == [0]
eps = pq.read_table(f"{{root}}/meta/episodes/chunk-000/file-000.parquet").to_pylist()
assert [e["episode_index"] for e in eps] == [0, 1, 2]
assert [e["phasebench/split"] for e in eps] == ["train", "train", "val"]
for e in eps:
    assert e["length"] == 16 and e["dataset_to_index"] - e["dataset_from_index"] == 16, e
    assert e["tasks"] == [tasks.column("task").to_pylist()[0]], e
    assert (e["data/chunk_index"], e["data/file_index"]) == (0, 0), e
    rows = data[e["dataset_from_index"]:e["dataset_to_index"]]
    assert all(r["episode_index"] == e["episode_index"] for r in rows)
    assert [r["frame_index"] for r in rows] == list(range(16))
    assert [r["timestamp"] for r in rows] == [float(p) for p in range(16)]
    # The phasebench rows of this episode: phase, count and the PNG bytes of every view.
    split, pid = e["phasebench/split"], e["phasebench/episode_id"]
    native = pq.read_table(glob.glob(f"{{src}}/data/{{split}}/*.parquet")).to_pylist()
    native = {{(r["view"], r["phase"]): r for r in native if r["episode_id"] == pid}}
    assert len(native) == 64
    for r in rows:
        p = r["frame_index"]
        assert r["phase"] == p and r["count"] == native[(0, p)]["count"], r["count"]
        for v, c in enumerate(cams):
            assert r[c]["bytes"] == native[(v, p)]["image"]["bytes"], (pid, v, p)
stats = json.load(open(f"{{root}}/meta/stats.json"))
assert stats["phase"]["min"] == [0.0] and stats["phase"]["max"] == [15.0], stats["phase"]
assert len(stats[cams[0]]["mean"]) == 3 and stats[cams[0]]["count"] == [48], stats[cams[0]]
source = json.load(open(f"{{root}}/meta/phasebench.json"))
assert source["robot_camera"] == "observation.images.camera_3", source
hf = json.loads(pq.read_schema(glob.glob(f"{{root}}/data/chunk-000/*.parquet")[0]).metadata[b"huggingface"])
assert hf["info"]["features"][cams[0]] == {{"_type": "Image"}}, hf
"#,
        root = out.display().to_string(),
        src = fixture().display().to_string(),
    );
    python_pyarrow(&script);
    // Nothing half-written is left beside it.
    assert!(!tmp.path().join("lr.partial").exists());
}

#[test]
#[expect(
    clippy::too_many_lines,
    reason = "one round trip per embedder, then the options"
)]
fn an_imported_export_scores_as_the_native_dataset_without_labels() {
    let tmp = tempfile::tempdir().unwrap();
    let lr = tmp.path().join("lr");
    assert!(export(&fixture(), &lr, &[]).status.success());
    let data = format!("lerobot:{}", lr.display());
    for embedder in ["pixels", "random-init:3"] {
        let native_out = tmp.path().join(format!("native-{embedder}"));
        let o = phasebench(&[
            "eval",
            "offline",
            "--data",
            fixture().to_str().unwrap(),
            "--split",
            "train",
            "--embedder",
            embedder,
            "--out",
            native_out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", text(&o));
        let lr_out = tmp.path().join(format!("lr-{embedder}"));
        let o = phasebench(&[
            "eval",
            "offline",
            "--data",
            &data,
            "--split",
            "train",
            "--embedder",
            embedder,
            "--out",
            lr_out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", text(&o));
        let t = text(&o);
        assert!(
            t.contains("camera observation.images.camera_3, 2 episodes, 32 frames"),
            "{t}"
        );
        let (native, imported) = (report(&native_out), report(&lr_out));
        let robot = native["alignment"]
            .as_array()
            .unwrap()
            .iter()
            .find(|a| a["view"] == 3)
            .unwrap()
            .clone();
        for k in [
            "pairs",
            "alignment_error",
            "kendall_tau",
            "tau_undefined",
            "tau_per_episode",
        ] {
            assert_eq!(
                imported["alignment"][k], robot[k],
                "{embedder}: alignment {k}"
            );
        }
        for k in [
            "pairs",
            "voc",
            "voc_undefined",
            "voc_per_episode",
            "distance_mean",
            "distance_std",
        ] {
            assert_eq!(
                imported["value_order"][k], native["value_order"][k],
                "{embedder}: {k}"
            );
        }
        assert_eq!(imported["embedder"]["name"], embedder);
        assert_eq!(imported["tasks"].as_object().unwrap().len(), 1);
    }
    // --resize and --camera: another camera, center-cropped and resized.
    let o = phasebench(&[
        "eval",
        "offline",
        "--data",
        &data,
        "--camera",
        "camera_0",
        "--resize",
        "16",
        "--embedder",
        "pixels",
        "--out",
        tmp.path().join("small").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("camera observation.images.camera_0, 3 episodes, 48 frames, 16x16 px"),
        "{}",
        text(&o)
    );
    // A camera that is not there is named with the ones that are.
    let o = phasebench(&[
        "eval",
        "offline",
        "--data",
        &data,
        "--camera",
        "wrist",
        "--embedder",
        "pixels",
        "--out",
        tmp.path().join("x").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o).contains("no camera \"wrist\" (cameras: observation.images.camera_0"),
        "{}",
        text(&o)
    );
}

#[test]
fn an_export_never_overwrites_without_force_nor_deletes_what_is_not_lerobot() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("lr");
    assert!(
        export(&fixture(), &out, &["--split", "val"])
            .status
            .success()
    );
    let o = export(&fixture(), &out, &[]);
    assert!(!o.status.success());
    assert!(
        text(&o).contains("already exists and is not empty; pass --force"),
        "{}",
        text(&o)
    );
    let o = export(&fixture(), &out, &["--force"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("3 episodes"), "{}", text(&o));
    // Something else at OUT survives even --force.
    let other = tmp.path().join("mine");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "keep me").unwrap();
    let o = export(&fixture(), &other, &["--force"]);
    assert!(!o.status.success());
    assert!(text(&o).contains("not a LeRobot dataset"), "{}", text(&o));
    assert_eq!(
        std::fs::read_to_string(other.join("notes.txt")).unwrap(),
        "keep me"
    );
    // A split it does not have is named.
    let o = export(&fixture(), &tmp.path().join("y"), &["--split", "test"]);
    assert!(text(&o).contains("no split named \"test\""), "{}", text(&o));
    // A truncated data file is reported by name on import.
    let file = out.join("data/chunk-000/file-000.parquet");
    let bytes = std::fs::read(&file).unwrap();
    std::fs::write(&file, &bytes[..bytes.len() / 2]).unwrap();
    let o = phasebench(&[
        "eval",
        "offline",
        "--data",
        &format!("lerobot:{}", out.display()),
        "--embedder",
        "pixels",
        "--out",
        tmp.path().join("z").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o).contains(&file.display().to_string()),
        "{}",
        text(&o)
    );
}

#[test]
fn a_camera_stored_as_video_is_decoded_by_ffmpeg_frame_for_frame() {
    // The export's robot camera re-encoded as one H.264 file (near-lossless: yuv444p, qp 0),
    // with the metadata LeRobot writes for video cameras (dtype video, video_path, each
    // episode's time range in the episodes table).
    let tmp = tempfile::tempdir().unwrap();
    let lr = tmp.path().join("lr");
    assert!(export(&fixture(), &lr, &[]).status.success());
    let script = format!(
        r#"
import json, os, subprocess
import pyarrow as pa, pyarrow.parquet as pq
root = {root:?}
key = "observation.images.camera_3"
frames = os.path.join(root, "frames")
os.makedirs(frames)
data = pq.read_table(os.path.join(root, "data/chunk-000/file-000.parquet")).to_pylist()
for r in data:
    open(os.path.join(frames, "f%05d.png" % r["index"]), "wb").write(r[key]["bytes"])
video = os.path.join(root, "videos", key, "chunk-000")
os.makedirs(video)
subprocess.run(["ffmpeg", "-v", "error", "-framerate", "1", "-i", os.path.join(frames, "f%05d.png"),
                "-c:v", "libx264", "-qp", "0", "-pix_fmt", "yuv444p", os.path.join(video, "file-000.mp4")],
               check=True)
info_path = os.path.join(root, "meta/info.json")
info = json.load(open(info_path))
info["features"][key]["dtype"] = "video"
info["video_path"] = "videos/{{video_key}}/chunk-{{chunk_index:03d}}/file-{{file_index:03d}}.mp4"
json.dump(info, open(info_path, "w"))
eps_path = os.path.join(root, "meta/episodes/chunk-000/file-000.parquet")
eps = pq.read_table(eps_path)
n = eps.num_rows
start = eps.column("dataset_from_index").to_pylist()
end = eps.column("dataset_to_index").to_pylist()
for name, values in [("chunk_index", [0] * n), ("file_index", [0] * n),
                     ("from_timestamp", [float(s) for s in start]),
                     ("to_timestamp", [float(e) for e in end])]:
    eps = eps.append_column(f"videos/{{key}}/{{name}}", pa.array(values))
pq.write_table(eps, eps_path)
"#,
        root = lr.display().to_string()
    );
    python_pyarrow(&script);
    let camera = ["--camera", "camera_3"];
    let video = score_pixels(&lr, &camera, &tmp.path().join("video"));
    assert_eq!(video["frames"], 48);
    // The native numbers of the same frames, through the image export.
    let clean = tmp.path().join("clean");
    assert!(export(&fixture(), &clean, &[]).status.success());
    let images = score_pixels(&clean, &camera, &tmp.path().join("images"));
    for (metric, k) in [("alignment", "kendall_tau"), ("value_order", "voc")] {
        let (v, i) = (
            video[metric][k].as_f64().unwrap(),
            images[metric][k].as_f64().unwrap(),
        );
        assert!(
            (v - i).abs() < 0.05,
            "{metric}.{k}: video {v} vs images {i}"
        );
    }
    // A missing video file is named.
    let file = lr.join("videos/observation.images.camera_3/chunk-000/file-000.mp4");
    std::fs::remove_file(&file).unwrap();
    let o = phasebench(&[
        "eval",
        "offline",
        "--data",
        &format!("lerobot:{}", lr.display()),
        "--camera",
        "camera_3",
        "--embedder",
        "pixels",
        "--out",
        tmp.path().join("gone").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        text(&o).contains(&file.display().to_string()),
        "{}",
        text(&o)
    );
}

/// `check(table)`: the `lerobot.frame_signals` v1 rules, as LeRobot's schema.py (PR #4554 at
/// commit 56d5080, `validate_frame_signal_table`) checks them, written here apart from the
/// writer. Returns the decoded metadata.
pub(crate) const FRAME_SIGNALS_CHECK: &str = r#"
import json, math
import pyarrow as pa, pyarrow.parquet as pq
RESERVED = ("index", "episode_index", "frame_index")

def check(t):
    raw = t.schema.metadata
    p = b"lerobot.reward_scoring."
    assert raw[p + b"format"] == b"lerobot.frame_signals", raw
    assert raw[p + b"schema_version"] == b"1", raw
    canon = lambda v: json.dumps(v, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()
    meta = {}
    for k in (b"provenance", b"descriptors", b"episode_indices"):
        meta[k.decode()] = json.loads(raw[p + k])
        assert raw[p + k] == canon(meta[k.decode()]), (k, raw[p + k])
    d = meta["descriptors"]
    assert isinstance(d, dict) and isinstance(meta["provenance"], dict), meta
    for name, v in d.items():
        assert name.strip() and name not in RESERVED, name
        assert set(v) == {"description", "direction", "bounds", "unit", "missing_values"}, v
        assert v["description"].strip() and v["direction"] in {"higher", "lower", "none"}, v
        assert v["missing_values"] in {"forbidden", "nan"}, v
        assert v["unit"] is None or v["unit"].strip(), v
        assert v["bounds"] is None or (len(v["bounds"]) == 2 and v["bounds"][0] <= v["bounds"][1]), v
    eps = meta["episode_indices"]
    assert eps == sorted(set(eps)) and all(e >= 0 for e in eps), eps
    assert set(t.column_names) == set(RESERVED) | set(d), t.column_names
    for c in RESERVED:
        assert t.schema.field(c).type == pa.int64() and t.column(c).null_count == 0, c
    idx, ep, fr = (t.column(c).to_pylist() for c in RESERVED)
    assert all(b > a for a, b in zip(idx, idx[1:])), "index strictly increasing"
    order = list(dict.fromkeys(ep))
    assert order == sorted(order) and set(order) <= set(eps), order
    for e in order:
        rows = [i for i, x in enumerate(ep) if x == e]
        f = [fr[i] for i in rows]
        assert all(x >= 0 for x in f) and all(b > a for a, b in zip(f, f[1:])), e
        assert len({idx[i] - fr[i] for i in rows}) == 1, e
    for name, v in d.items():
        col = t.column(name)
        assert col.null_count == 0 and (pa.types.is_floating(col.type) or pa.types.is_integer(col.type)), name
        for x in col.to_pylist():
            assert not math.isinf(x), name
            assert not (math.isnan(x) and v["missing_values"] == "forbidden"), name
            if v["bounds"] is not None and not math.isnan(x):
                assert v["bounds"][0] <= x <= v["bounds"][1], (name, x)
    return meta
"#;

#[test]
fn progress_signals_follow_lerobots_frame_signals_layout() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("signals.parquet");
    let data = fixture();
    let args = |data: &str, out: &Path| {
        phasebench(&[
            "progress",
            "--embedder",
            "pixels",
            "--data",
            data,
            "--split",
            "train",
            "--reference-episode",
            "0",
            "--out",
            out.to_str().unwrap(),
        ])
    };
    let o = args(data.to_str().unwrap(), &out);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("32 frames of 2 episodes"), "{}", text(&o));
    let o = args(data.to_str().unwrap(), &out);
    assert!(
        !o.status.success() && text(&o).contains("already exists"),
        "{}",
        text(&o)
    );
    // The same frames through a LeRobot export give the same signals.
    let lr = tmp.path().join("lr");
    assert!(export(&data, &lr, &[]).status.success());
    let from_lr = tmp.path().join("from-lr.parquet");
    let o = args(&format!("lerobot:{}", lr.display()), &from_lr);
    assert!(o.status.success(), "{}", text(&o));
    // The layout's rules (FRAME_SIGNALS_CHECK); LeRobot 0.4.4 does not ship that module.
    let script = format!(
        r#"
{FRAME_SIGNALS_CHECK}
t = pq.read_table({out:?})
meta = check(t)
assert meta["episode_indices"] == [0, 1], meta["episode_indices"]
d = meta["descriptors"]
assert sorted(d) == ["phasebench.progress", "phasebench.reference_phase", "progress_sparse"], d
assert d["phasebench.progress"]["missing_values"] == "nan", d
assert d["phasebench.reference_phase"]["missing_values"] == "forbidden", d
for v in d.values():
    assert v["direction"] == "higher" and v["bounds"] == [0.0, 1.0] and v["unit"] == "fraction", v
for name in d:
    assert t.schema.field(name).type == pa.float64()
prov = meta["provenance"]
assert prov["embedder"]["name"] == "pixels" and prov["reference_episode"] == 0, prov
assert len(prov["data"]["dataset_sha256"]) == 64, prov
rows = t.to_pylist()
assert [r["index"] for r in rows] == list(range(32))
for r in rows:
    assert 0.0 <= r["phasebench.progress"] <= 1.0 and 0.0 <= r["phasebench.reference_phase"] <= 1.0
    if r["frame_index"] == 15:
        assert r["phasebench.progress"] == 1.0, r
    if r["episode_index"] == 0:
        # The reference itself: every frame is its own nearest neighbour.
        assert r["phasebench.reference_phase"] == r["frame_index"] / 15, r
other = pq.read_table({from_lr:?})
check(other)
assert t.column("progress_sparse").to_pylist() == t.column("phasebench.progress").to_pylist()
for c in ["index", "episode_index", "frame_index", "phasebench.progress", "phasebench.reference_phase"]:
    assert other.column(c).to_pylist() == t.column(c).to_pylist(), c
"#,
        out = out.display().to_string(),
        from_lr = from_lr.display().to_string(),
    );
    python_pyarrow(&script);
    // A reference that is not among the frames is named.
    let o = phasebench(&[
        "progress",
        "--embedder",
        "pixels",
        "--data",
        data.to_str().unwrap(),
        "--split",
        "train",
        "--reference-episode",
        "9",
        "--out",
        tmp.path().join("x.parquet").to_str().unwrap(),
    ]);
    assert!(
        text(&o).contains("--reference-episode 9: no such episode"),
        "{}",
        text(&o)
    );
}

#[test]
fn an_export_with_video_cameras_reads_back_close_to_its_images() {
    let tmp = tempfile::tempdir().unwrap();
    let (video, images) = (tmp.path().join("video"), tmp.path().join("images"));
    let o = export(&fixture(), &video, &["--video", "h264"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(export(&fixture(), &images, &[]).status.success());
    let script = format!(
        r#"
import glob, json
import pyarrow.parquet as pq
root = {root:?}
info = json.load(open(f"{{root}}/meta/info.json"))
key = "observation.images.camera_3"
assert info["features"][key]["dtype"] == "video", info["features"][key]
assert info["features"][key]["info"]["video.codec"] == "h264", info["features"][key]
assert info["video_path"] == "videos/{{video_key}}/chunk-{{chunk_index:03d}}/file-{{file_index:03d}}.mp4"
assert len(glob.glob(f"{{root}}/videos/*/chunk-000/file-000.mp4")) == 4
assert key not in pq.read_schema(f"{{root}}/data/chunk-000/file-000.parquet").names
eps = pq.read_table(f"{{root}}/meta/episodes/chunk-000/file-000.parquet").to_pylist()
assert [(e[f"videos/{{key}}/from_timestamp"], e[f"videos/{{key}}/to_timestamp"]) for e in eps] == [(0.0, 16.0), (16.0, 32.0), (32.0, 48.0)]
assert not glob.glob(f"{{root}}/ffmpeg-*.log")
"#,
        root = video.display().to_string()
    );
    python_pyarrow(&script);
    let (v, i) = (
        score_pixels(&video, &[], &tmp.path().join("v")),
        score_pixels(&images, &[], &tmp.path().join("i")),
    );
    assert_eq!(v["camera"], "observation.images.camera_3");
    for (metric, k) in [("alignment", "kendall_tau"), ("value_order", "voc")] {
        let (a, b) = (
            v[metric][k].as_f64().unwrap(),
            i[metric][k].as_f64().unwrap(),
        );
        assert!(
            (a - b).abs() < 0.15,
            "{metric}.{k}: video {a} vs images {b}"
        );
    }
    // AV1 (SVT-AV1) cannot encode frames this small: refused before anything is written.
    let o = export(&fixture(), &tmp.path().join("av1"), &["--video", "av1"]);
    assert!(!o.status.success());
    assert!(text(&o).contains("at least 64x64"), "{}", text(&o));
    assert!(!tmp.path().join("av1").exists());
}
