//! Nothing a run reads is lost: every command's every output flag, aimed at
//! each input of the run, is refused before any work (exit code 1 or 2, the
//! message naming the flag and the path), and every file of the run is
//! byte-identical afterwards. Plus the races and leftovers of folder
//! outputs: two runs onto one `--out`, and a killed run's hidden folder.

mod common;

use common::{itertag, repo, run, snapshot, stderr};
use std::collections::BTreeMap;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The inputs every run below reads: a config, a camera file, a rendered
/// dataset, a bundle, a filter and an identifier.
struct World {
    root: PathBuf,
    config: PathBuf,
    camera: PathBuf,
    dataset: PathBuf,
    model: PathBuf,
    filter: PathBuf,
    identifier: PathBuf,
}

fn world() -> &'static World {
    static WORLD: OnceLock<World> = OnceLock::new();
    WORLD.get_or_init(|| {
        let root = Path::new(env!("CARGO_TARGET_TMPDIR")).join("outputs-fuzz");
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).expect("mkdir");
        let config = root.join("part.json");
        std::fs::copy(repo().join("configs/bridging_link.json"), &config).expect("copy");
        // Refused runs never read it: any text will do.
        let camera = root.join("camera.yaml");
        std::fs::write(&camera, "%YAML:1.0\n# a camera file\n").expect("write");
        let dataset = root.join("ds");
        run(itertag()
            .args(["synth", "--config"])
            .arg(&config)
            .arg("--out")
            .arg(&dataset)
            .args(["--images", "12", "--train", "8", "--seed", "4"]));
        let model = root.join("model");
        run(itertag()
            .args(["train", "--dataset"])
            .arg(&dataset)
            .arg("--out")
            .arg(&model));
        let filter = root.join("filter.json");
        run(itertag()
            .args(["train-filter", "--dataset"])
            .arg(&dataset)
            .arg("--out")
            .arg(&filter));
        let identifier = root.join("identifier.json");
        run(itertag()
            .args(["train-identifier", "--config"])
            .arg(&config)
            .arg("--out")
            .arg(&identifier)
            .args(["--views", "200", "--max-iterations", "5"]));
        World {
            root,
            config,
            camera,
            dataset,
            model,
            filter,
            identifier,
        }
    })
}

/// The places an output could destroy an input `path`: the path itself,
/// and for a folder its files (each of them, up to a few per folder), its
/// sub-folders and the folder it is in.
fn aimed_at(path: &Path) -> Vec<PathBuf> {
    let mut targets = vec![path.to_path_buf()];
    if path.is_dir() {
        targets.push(path.join(".."));
        let mut stack = vec![path.to_path_buf()];
        while let Some(d) = stack.pop() {
            let mut entries: Vec<PathBuf> = std::fs::read_dir(&d)
                .expect("ls")
                .map(|e| e.expect("entry").path())
                .collect();
            entries.sort();
            for p in entries.into_iter().take(4) {
                if p.is_dir() {
                    stack.push(p.clone());
                }
                targets.push(p);
            }
        }
    } else if let Some(parent) = path.parent() {
        targets.push(parent.to_path_buf());
    }
    targets
}

/// One command line with an output flag: `args` holds `@` where the output
/// goes; `inputs` are what the run reads.
struct Case {
    args: Vec<OsString>,
    flag: &'static str,
    inputs: Vec<PathBuf>,
}

fn case(flag: &'static str, args: &[&dyn AsRef<std::ffi::OsStr>], inputs: &[&Path]) -> Case {
    Case {
        args: args.iter().map(|a| a.as_ref().to_os_string()).collect(),
        flag,
        inputs: inputs.iter().map(|p| p.to_path_buf()).collect(),
    }
}

fn cases(w: &World) -> Vec<Case> {
    let images = w.dataset.join("images");
    let one = images.join("000001.png");
    let two = images.join("000002.png");
    let (ds, m, cfg, cam) = (&w.dataset, &w.model, &w.config, &w.camera);
    vec![
        case(
            "--out",
            &[
                &"synth",
                &"--config",
                cfg,
                &"--out",
                &"@",
                &"--images",
                &"2",
            ],
            &[cfg],
        ),
        case(
            "--out",
            &[
                &"synth",
                &"--config",
                cfg,
                &"--out",
                &"@",
                &"--images",
                &"2",
                &"--force",
            ],
            &[cfg],
        ),
        case(
            "--out",
            &[&"train", &"--dataset", ds, &"--out", &"@", &"--camera", cam],
            &[ds, cam],
        ),
        case(
            "--out",
            &[&"train", &"--dataset", ds, &"--out", &"@", &"--force"],
            &[ds],
        ),
        case(
            "--out",
            &[&"detect", &"--model", m, &images, &"--out", &"@"],
            &[m, &images],
        ),
        case(
            "--out",
            &[
                &"degrade",
                &"--dataset",
                ds,
                &"--out",
                &"@",
                &"--chain",
                &"noise=2,jpeg=50",
                &"--force",
            ],
            &[ds],
        ),
        case(
            "--out",
            &[
                &"degrade", &one, &two, &"--out", &"@", &"--chain", &"noise=2",
            ],
            &[&one, &two],
        ),
        case(
            "--out",
            &[
                &"detect",
                &"--model",
                m,
                ds,
                &"--out",
                &"@",
                &"--camera",
                cam,
            ],
            &[m, ds, cam],
        ),
        case(
            "--out",
            &[&"detect", &"--model", m, &one, &two, &"--out", &"@"],
            &[&one, &two],
        ),
        case(
            "--annotate",
            &[&"detect", &"--model", m, &one, &two, &"--annotate", &"@"],
            &[&one, &two, m],
        ),
        case(
            "--annotate",
            &[&"detect", &"--model", m, &images, &"--annotate", &"@"],
            &[&images],
        ),
        case(
            "--out",
            &[
                &"track",
                &"--model",
                m,
                &images,
                &"--out",
                &"@",
                &"--camera",
                cam,
            ],
            &[m, &images, cam],
        ),
        case(
            "--annotate",
            &[&"track", &"--model", m, &images, &"--annotate", &"@"],
            &[m, &images],
        ),
        case(
            "--out",
            &[&"evaluate", &"--model", m, &"--dataset", ds, &"--out", &"@"],
            &[m, ds],
        ),
        case(
            "--out",
            &[
                &"evaluate",
                &"--model",
                m,
                &"--dataset",
                ds,
                &"--out",
                &"@",
                &"--camera",
                cam,
                &"--force",
            ],
            &[cam],
        ),
        case(
            "--detections",
            &[
                &"evaluate",
                &"--model",
                m,
                &"--dataset",
                ds,
                &"--out",
                &w.root.join("fresh-report"),
                &"--detections",
                &"@",
            ],
            &[m, ds],
        ),
        case(
            "--annotate",
            &[
                &"candidates",
                &"--config",
                cfg,
                &one,
                &"--annotate",
                &"@",
                &"--filter",
                &w.filter,
            ],
            &[cfg, &one, &w.filter],
        ),
        case(
            "--out",
            &[&"train-filter", &"--dataset", ds, &"--out", &"@"],
            &[ds],
        ),
        case(
            "--out",
            &[&"train-identifier", &"--config", cfg, &"--out", &"@"],
            &[cfg],
        ),
        case(
            "--out",
            &[
                &"identification-report",
                &"--dataset",
                ds,
                &"--identifier",
                &w.identifier,
                &"--model",
                m,
                &"--out",
                &"@",
            ],
            &[ds, &w.identifier, m],
        ),
    ]
}

#[test]
fn no_output_flag_of_any_command_overwrites_an_input() {
    let w = world();
    let before = snapshot(&w.root);
    let mut tried = 0;
    for case in cases(w) {
        let mut targets: Vec<PathBuf> = case.inputs.iter().flat_map(|p| aimed_at(p)).collect();
        targets.dedup();
        for target in targets {
            let args: Vec<OsString> = case
                .args
                .iter()
                .map(|a| {
                    if a == "@" {
                        target.clone().into_os_string()
                    } else {
                        a.clone()
                    }
                })
                .collect();
            let shown = format!(
                "itertag {}",
                args.iter()
                    .map(|a| a.to_string_lossy())
                    .collect::<Vec<_>>()
                    .join(" ")
            );
            let out = itertag().args(&args).output().expect("run");
            let err = stderr(&out);
            assert!(
                matches!(out.status.code(), Some(1 | 2)),
                "{shown}: exit {:?} (expected a refusal with 1 or 2)\n{err}",
                out.status.code()
            );
            let name = target
                .file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
            assert!(
                err.contains(case.flag) && (err.contains(&name) || name == ".."),
                "{shown}: the message names neither the flag {} nor the path\n{err}",
                case.flag
            );
            assert!(!err.contains("panicked"), "{shown}: {err}");
            let after = snapshot(&w.root);
            assert!(
                after == before,
                "{shown}: files changed: {:?}",
                changed(&before, &after)
            );
            tried += 1;
        }
    }
    assert!(tried > 150, "only {tried} command lines were tried");
}

fn changed(a: &BTreeMap<PathBuf, Vec<u8>>, b: &BTreeMap<PathBuf, Vec<u8>>) -> Vec<PathBuf> {
    let mut paths: Vec<PathBuf> = a
        .iter()
        .filter(|(p, bytes)| b.get(*p) != Some(*bytes))
        .map(|(p, _)| p.clone())
        .collect();
    paths.extend(b.keys().filter(|p| !a.contains_key(*p)).cloned());
    paths
}

#[test]
fn outputs_of_one_run_never_overwrite_each_other() {
    let w = world();
    let tmp = tempfile::tempdir().expect("tmp");
    let ann = tmp.path().join("annz");
    let images = w.dataset.join("images");
    let o = itertag()
        .args(["detect", "--model"])
        .arg(&w.model)
        .arg(&images)
        .arg("--annotate")
        .arg(&ann)
        .arg("--out")
        .arg(ann.join("000002.png"))
        .output()
        .expect("run");
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("000002.png") && stderr(&o).contains("--annotate"),
        "{}",
        stderr(&o)
    );
    assert!(
        !ann.join("000002.png").exists(),
        "nothing written before the refusal"
    );
    let report = tmp.path().join("report");
    let o = itertag()
        .args(["evaluate", "--model"])
        .arg(&w.model)
        .arg("--dataset")
        .arg(&w.dataset)
        .arg("--out")
        .arg(&report)
        .arg("--detections")
        .arg(report.join("detections.jsonl"))
        .output()
        .expect("run");
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--detections"), "{}", stderr(&o));
}

#[test]
fn files_and_folders_of_another_kind_are_never_replaced() {
    let w = world();
    let tmp = tempfile::tempdir().expect("tmp");
    let notes = tmp.path().join("notes.txt");
    std::fs::write(&notes, "mine").expect("write");
    let photos = tmp.path().join("photos");
    std::fs::create_dir_all(&photos).expect("mkdir");
    std::fs::write(photos.join("a.jpg"), "jpeg").expect("write");
    let o = itertag()
        .args(["detect", "--model"])
        .arg(&w.model)
        .arg(w.dataset.join("images/000001.png"))
        .arg("--out")
        .arg(&notes)
        .output()
        .expect("run");
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("does not hold detection results"),
        "{}",
        stderr(&o)
    );
    for args in [
        vec!["train", "--force"],
        vec!["synth", "--force"],
        vec!["evaluate", "--force"],
    ] {
        let mut cmd = itertag();
        match args[0] {
            "train" => cmd.args(["train", "--dataset"]).arg(&w.dataset),
            "synth" => cmd
                .args(["synth", "--images", "2", "--config"])
                .arg(&w.config),
            _ => cmd
                .args(["evaluate", "--model"])
                .arg(&w.model)
                .arg("--dataset")
                .arg(&w.dataset),
        };
        let o = cmd
            .arg("--out")
            .arg(&photos)
            .arg(args[1])
            .output()
            .expect("run");
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("never replaced"),
            "{args:?}: {}",
            stderr(&o)
        );
        assert_eq!(std::fs::read(photos.join("a.jpg")).expect("kept"), b"jpeg");
    }
    assert_eq!(std::fs::read(&notes).expect("kept"), b"mine");
    // An earlier bundle is replaced only with --force.
    let o = itertag()
        .args(["train", "--dataset"])
        .arg(&w.dataset)
        .arg("--out")
        .arg(&w.model)
        .output()
        .expect("run");
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--force"), "{}", stderr(&o));
}

#[test]
fn two_synth_runs_onto_one_folder_leave_one_dataset_and_one_error() {
    let w = world();
    let tmp = tempfile::tempdir().expect("tmp");
    let out = tmp.path().join("same");
    let spawn = |seed: &str| {
        itertag()
            .args([
                "synth", "--images", "8", "--train", "0", "--seed", seed, "--config",
            ])
            .arg(&w.config)
            .arg("--out")
            .arg(&out)
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("spawn")
    };
    let (a, b) = (spawn("1"), spawn("2"));
    let (a, b) = (
        a.wait_with_output().expect("a"),
        b.wait_with_output().expect("b"),
    );
    let ok = [&a, &b].iter().filter(|o| o.status.success()).count();
    assert_eq!(
        ok,
        1,
        "exactly one succeeds:\n{}\n{}",
        stderr(&a),
        stderr(&b)
    );
    let failed = if a.status.success() { &b } else { &a };
    assert!(
        matches!(failed.status.code(), Some(1 | 2)),
        "{}",
        stderr(failed)
    );
    itertag_core::Dataset::load(&out).expect("the survivor is whole");
    let hidden: Vec<_> = std::fs::read_dir(tmp.path())
        .expect("ls")
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with('.'))
        .collect();
    assert!(hidden.is_empty(), "{hidden:?}");
}

#[test]
fn a_killed_synth_leaves_nothing_behind_after_the_next_run() {
    let w = world();
    let tmp = tempfile::tempdir().expect("tmp");
    let out = tmp.path().join("killed");
    let mut child = itertag()
        .args([
            "synth",
            "--images",
            "400",
            "--train",
            "0",
            "--threads",
            "1",
            "--config",
        ])
        .arg(&w.config)
        .arg("--out")
        .arg(&out)
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("spawn");
    let partial = tmp.path().join(format!(".killed.partial-{}", child.id()));
    let started = std::time::Instant::now();
    while !partial.join("images").is_dir() && started.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().expect("kill");
    child.wait().expect("wait");
    assert!(partial.is_dir(), "the killed run left its hidden folder");
    let o = run(itertag()
        .args(["synth", "--images", "2", "--train", "0", "--config"])
        .arg(&w.config)
        .arg("--out")
        .arg(&out));
    assert!(
        stderr(&o).contains("leftover of an interrupted run"),
        "{}",
        stderr(&o)
    );
    assert!(!partial.exists());
    itertag_core::Dataset::load(&out).expect("dataset");
}
