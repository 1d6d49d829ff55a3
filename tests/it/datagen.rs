//! `phasebench datagen` end to end (issue #3): valid datasets for both tasks, ground truth that
//! matches the world, byte-identical reruns, slices in separate processes merged to the same
//! bytes as one run, and bad arguments refused before any work.

use std::path::Path;

use phasebench_dataset::Dataset;
use phasebench_dataset::manifest::list_files;

use crate::{phasebench, phasebench_on, text};

fn all_bytes(root: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files = list_files(root).unwrap();
    files.push("manifest.json".into());
    files
        .into_iter()
        .map(|f| {
            let bytes = std::fs::read(root.join(&f)).unwrap();
            (f, bytes)
        })
        .collect()
}

fn generate(args: &[&str], out: &Path) {
    let mut all = vec!["datagen"];
    all.extend_from_slice(args);
    all.push("--out");
    let output = phasebench_on(&all, out);
    assert!(output.status.success(), "{}", text(&output));
}

const COUNTING: &[&str] = &[
    "--task",
    "counting",
    "--episodes",
    "3",
    "--ood-episodes",
    "1",
    "--resolution",
    "24",
    "--seed",
    "11",
    "--val-fraction",
    "0.34",
];

#[test]
fn counting_dataset_is_valid_and_counts_match_the_world() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("counting");
    generate(COUNTING, &out);
    let v = phasebench_on(&["dataset", "validate"], &out);
    assert!(v.status.success(), "{}", text(&v));
    let ds = Dataset::open(&out).unwrap();
    assert_eq!(
        ds.info().splits.keys().collect::<Vec<_>>(),
        ["test_ood", "train", "val"]
    );
    for split in ["train", "val", "test_ood"] {
        for rows in ds.episodes(split).unwrap() {
            let rows = rows.unwrap();
            let episode = rows[0].episode_id;
            let log = ds.episode_log(episode).unwrap();
            for row in &rows {
                // Phase k: k objects moved out of C.
                assert_eq!(
                    row.count,
                    15 - u32::from(row.phase),
                    "episode {episode} phase {}",
                    row.phase
                );
                // Recount from the logged object positions with the area's definition.
                let scene = log.scene[&row.phase].as_counting().unwrap();
                let in_c = scene
                    .objects
                    .iter()
                    .filter(|o| o.position[0].abs() <= 1.0 && o.position[1].abs() <= 1.0)
                    .count();
                assert_eq!(in_c, row.count as usize);
                assert_eq!(scene.objects_in_area, row.count);
                assert!(scene.objects.iter().all(|o| !(o.in_area && o.in_storage)));
                // The robot stands where its head camera is: the head camera's standoff
                // outside C (world version 3: 0.16 m; issue #21).
                let robot = scene.robot.expect("counting scenes record the robot");
                let [x, y] = robot.position;
                let outside = ((x.abs() - 1.0).max(0.0)).hypot((y.abs() - 1.0).max(0.0));
                let standoff =
                    phasebench_datagen::cameras::Framing::of(phasebench_datagen::WORLD_VERSION)
                        .head_standoff;
                assert!((outside - standoff).abs() < 1e-4, "{robot:?}");
            }
            // Views differ, and phases differ.
            let png = |v: u16, p: u16| {
                &rows
                    .iter()
                    .find(|r| r.view == v && r.phase == p)
                    .unwrap()
                    .png
            };
            assert_ne!(png(0, 0), png(1, 0));
            assert_ne!(png(0, 0), png(0, 15));
        }
    }
    let ood: serde_json::Value = {
        let row = ds.frames("test_ood").unwrap().next().unwrap().unwrap();
        serde_json::from_str(&row.randomization).unwrap()
    };
    assert_eq!(ood["preset"], "ood");
}

#[test]
fn pouring_dataset_is_valid_and_counts_match_the_cup() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("pouring");
    generate(
        &[
            "--task",
            "pouring",
            "--episodes",
            "1",
            "--resolution",
            "16",
            "--seed",
            "2",
        ],
        &out,
    );
    let v = phasebench_on(&["dataset", "validate"], &out);
    assert!(v.status.success(), "{}", text(&v));
    let ds = Dataset::open(&out).unwrap();
    let log = ds.episode_log(0).unwrap();
    for row in ds.frames("train").unwrap() {
        let row = row.unwrap();
        assert_eq!(row.count, 23 * u32::from(row.phase));
        let scene = log.scene[&row.phase].as_pouring().unwrap();
        assert_eq!(
            scene.particles.len(),
            row.count as usize,
            "no particle spilled"
        );
        assert_eq!(scene.particles_in_cup, row.count);
    }
}

#[test]
fn same_config_and_seed_give_the_same_bytes_and_slices_merge_to_them() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    generate(COUNTING, &a);
    generate(COUNTING, &b);
    assert!(all_bytes(&a) == all_bytes(&b), "two runs differ");

    // Two slices in separate processes, merged.
    let mut slices = Vec::new();
    for i in 0..2 {
        let slice = dir.path().join(format!("slice{i}"));
        let index = i.to_string();
        let mut args = COUNTING.to_vec();
        args.extend(["--shard-index", index.as_str(), "--num-shards", "2"]);
        generate(&args, &slice);
        slices.push(slice);
    }
    let merged = dir.path().join("merged");
    let out = phasebench(&[
        "dataset",
        "merge",
        slices[0].to_str().unwrap(),
        slices[1].to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out));
    let (one, many) = (all_bytes(&a), all_bytes(&merged));
    assert_eq!(
        one.iter().map(|f| &f.0).collect::<Vec<_>>(),
        many.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for ((name, x), (_, y)) in one.iter().zip(&many) {
        assert!(x == y, "{name} differs between one run and merged slices");
    }
    // A missing slice is refused by name.
    let out = phasebench(&[
        "dataset",
        "merge",
        slices[0].to_str().unwrap(),
        "--out",
        dir.path().join("m2").to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(
        text(&out).contains("slice indices [1] of 0..2 are missing"),
        "{}",
        text(&out)
    );
}

#[test]
#[expect(
    clippy::too_many_lines,
    reason = "one table of bad arguments, each with the message it must print"
)]
fn bad_arguments_fail_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ds");
    let o = out.to_str().unwrap();
    for (args, expected) in [
        (
            vec![
                "datagen",
                "--task",
                "folding",
                "--episodes",
                "1",
                "--out",
                o,
            ],
            "folding",
        ),
        (
            vec![
                "datagen",
                "--task",
                "counting",
                "--episodes",
                "0",
                "--out",
                o,
            ],
            "--episodes: must be at least 1",
        ),
        (
            vec![
                "datagen",
                "--task",
                "counting",
                "--episodes",
                "2000000",
                "--out",
                o,
            ],
            "--episodes: at most",
        ),
        (
            vec![
                "datagen",
                "--task",
                "counting",
                "--episodes",
                "1",
                "--resolution",
                "8",
                "--out",
                o,
            ],
            "--resolution: 8 is outside 16..=1024",
        ),
        (
            vec![
                "datagen",
                "--task",
                "counting",
                "--episodes",
                "1",
                "--resolution",
                "2048",
                "--out",
                o,
            ],
            "--resolution: 2048",
        ),
        (
            vec![
                "datagen",
                "--task",
                "counting",
                "--episodes",
                "1",
                "--shard-index",
                "2",
                "--num-shards",
                "2",
                "--out",
                o,
            ],
            "--shard-index: 2 is not in 0..2",
        ),
    ] {
        let output = phasebench(&args);
        assert!(!output.status.success(), "{args:?}");
        assert!(
            text(&output).contains(expected),
            "{args:?}: {}",
            text(&output)
        );
        assert!(!out.exists(), "{args:?} wrote output");
    }
    // An existing dataset is not overwritten without --force.
    generate(
        &[
            "--task",
            "counting",
            "--episodes",
            "1",
            "--resolution",
            "16",
        ],
        &out,
    );
    let before = std::fs::read(out.join("manifest.json")).unwrap();
    let output = phasebench_on(
        &[
            "datagen",
            "--task",
            "counting",
            "--episodes",
            "1",
            "--resolution",
            "16",
            "--seed",
            "9",
            "--out",
        ],
        &out,
    );
    assert!(!output.status.success());
    assert!(text(&output).contains("--force"), "{}", text(&output));
    assert_eq!(std::fs::read(out.join("manifest.json")).unwrap(), before);
}

#[test]
fn preview_writes_a_contact_sheet() {
    let dir = tempfile::tempdir().unwrap();
    let sheet = dir.path().join("sheet.png");
    let out = phasebench(&[
        "datagen",
        "preview",
        "--task",
        "counting",
        "--resolution",
        "16",
        "--out",
        sheet.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("[15, 14, 13, 12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1, 0]"),
        "{}",
        text(&out)
    );
    let info = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(&sheet).unwrap(),
    ))
    .read_info()
    .unwrap()
    .info()
    .clone();
    assert_eq!(
        (info.width, info.height),
        (16 * 16 + 17 * 2, 4 * 16 + 5 * 2)
    );
}

#[test]
fn no_graphics_adapter_is_a_clear_error_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ds");
    // Ask wgpu for a backend this platform does not have.
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_phasebench"))
        .args([
            "datagen",
            "--task",
            "counting",
            "--episodes",
            "1",
            "--out",
            out.to_str().unwrap(),
        ])
        .env("WGPU_BACKEND", "metal")
        .output()
        .unwrap();
    assert!(!output.status.success());
    let t = text(&output);
    assert!(
        t.contains("no graphics adapter found") && t.contains("apt-get install"),
        "{t}"
    );
    assert!(!out.exists(), "nothing written");
}
