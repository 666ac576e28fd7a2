//! `itertag degrade` and `itertag synth --chain` end to end: a degraded
//! copy keeps the labels and changes the images, the same seed gives the
//! same bytes, outputs never replace inputs, a bad spec names its key, and
//! plain `synth` is unchanged by the option.

mod common;

use std::path::Path;

use common::{itertag, run, snapshot, stderr};

const SPEC: &str =
    "defocus=1.5,gain=0.45,offset=5,noise=3,hot=2e-4,speckle=1e-4,interlace=1.5,jpeg=35";

/// Renders a small dataset of the knuckle config at `out`.
fn synth(out: &Path, extra: &[&str]) {
    run(itertag()
        .args(["synth", "--images", "3", "--train", "1", "--seed", "4"])
        .arg("--config")
        .arg(common::repo().join("configs/knuckle.json"))
        .arg("--out")
        .arg(out)
        .args(extra));
}

fn degrade(input: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    itertag()
        .arg("degrade")
        .arg("--dataset")
        .arg(input)
        .arg("--out")
        .arg(out)
        .args(["--chain", SPEC])
        .args(extra)
        .output()
        .expect("run")
}

fn images(dir: &Path) -> Vec<Vec<u8>> {
    (1..=3)
        .map(|k| std::fs::read(dir.join(format!("images/{k:06}.png"))).expect("image"))
        .collect()
}

#[test]
fn a_degraded_copy_keeps_the_labels_changes_the_images_and_is_reproducible() {
    let t = tempfile::tempdir().expect("tempdir");
    let ds = t.path().join("ds");
    synth(&ds, &[]);
    let before = snapshot(&ds);
    let (a, b, c) = (t.path().join("a"), t.path().join("b"), t.path().join("c"));
    for (out, seed) in [(&a, "1"), (&b, "1"), (&c, "2")] {
        let o = degrade(&ds, out, &["--seed", seed]);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(
            stderr(&o).contains("wrote 3 degraded images"),
            "{}",
            stderr(&o)
        );
    }
    assert_eq!(snapshot(&ds), before, "the input is left alone");
    for file in ["labels.json", "constellation.json"] {
        assert_eq!(
            std::fs::read(a.join(file)).expect("copy"),
            std::fs::read(ds.join(file)).expect("input"),
            "{file}"
        );
    }
    let (orig, ia, ib, ic) = (images(&ds), images(&a), images(&b), images(&c));
    for k in 0..3 {
        assert_ne!(ia[k], orig[k], "image {k} degraded");
        assert_eq!(ia[k], ib[k], "image {k}: same seed, same bytes");
        assert_ne!(ia[k], ic[k], "image {k}: other seed, other noise");
    }
    // A degraded copy is a dataset: degrading it again works, and --force
    // replaces an earlier copy only.
    let o = degrade(&ds, &a, &[]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--force"), "{}", stderr(&o));
    let o = degrade(&ds, &a, &["--force", "--seed", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(images(&a), ic);
}

#[test]
fn degrade_refuses_its_input_as_output_and_a_bad_spec() {
    let t = tempfile::tempdir().expect("tempdir");
    let ds = t.path().join("ds");
    synth(&ds, &[]);
    let before = snapshot(&ds);
    for out in [ds.clone(), ds.join("images"), t.path().to_path_buf()] {
        let o = degrade(&ds, &out, &["--force"]);
        assert_eq!(
            o.status.code(),
            Some(2),
            "{}: {}",
            out.display(),
            stderr(&o)
        );
        assert!(stderr(&o).contains("--out"), "{}", stderr(&o));
    }
    assert_eq!(snapshot(&ds), before);
    let out = t.path().join("out");
    for (spec, named) in [
        ("gain=0.5,blur=2", "`blur`"),
        ("noise", "`noise`"),
        ("jpeg=150", "`jpeg`"),
        ("gain=-1", "`gain`"),
    ] {
        let o = itertag()
            .arg("degrade")
            .arg("--dataset")
            .arg(&ds)
            .arg("--out")
            .arg(&out)
            .args(["--chain", spec])
            .output()
            .expect("run");
        assert_eq!(o.status.code(), Some(2), "{spec}");
        let e = stderr(&o);
        assert!(e.contains(named) && e.contains("--chain"), "{spec}: {e}");
        assert!(!e.contains("panicked"), "{e}");
    }
    assert!(!out.exists());
}

#[test]
fn image_mode_refuses_the_image_folder_itself_as_out_naming_out() {
    let t = tempfile::tempdir().expect("tempdir");
    let ds = t.path().join("ds");
    synth(&ds, &[]);
    let before = snapshot(&ds);
    let o = itertag()
        .arg("degrade")
        .arg(ds.join("images"))
        .arg("--out")
        .arg(ds.join("images"))
        .args(["--chain", "jpeg=30"])
        .output()
        .expect("run");
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains("--out") && e.contains("it is the input folder") && !e.contains("--annotate"),
        "{e}"
    );
    assert_eq!(snapshot(&ds), before);
}

#[test]
fn degrade_writes_plain_images_and_skips_a_bad_one() {
    let t = tempfile::tempdir().expect("tempdir");
    let ds = t.path().join("ds");
    synth(&ds, &[]);
    std::fs::write(ds.join("images/broken.png"), b"not a png").expect("write");
    let out = t.path().join("out");
    let o = itertag()
        .arg("degrade")
        .arg(ds.join("images"))
        .arg("--out")
        .arg(&out)
        .args(["--chain", "noise=4,jpeg=30"])
        .output()
        .expect("run");
    assert!(o.status.success(), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("broken.png") && e.contains("skipped"), "{e}");
    for k in 1..=3 {
        let name = format!("{k:06}.png");
        let bytes = std::fs::read(out.join(&name)).expect("written");
        assert!(bytes.starts_with(b"\x89PNG"));
        assert_ne!(
            bytes,
            std::fs::read(ds.join("images").join(&name)).expect("input")
        );
    }
    assert!(!out.join("broken.png").exists());
}

#[test]
fn synth_chain_degrades_the_images_and_plain_synth_is_unchanged() {
    let t = tempfile::tempdir().expect("tempdir");
    let (plain, again, chained) = (t.path().join("p"), t.path().join("q"), t.path().join("c"));
    synth(&plain, &[]);
    synth(&again, &["--threads", "1"]);
    synth(&chained, &["--chain", SPEC]);
    // The labels are the renderer's; only the images change.
    assert_eq!(
        std::fs::read(plain.join("labels.json")).expect("labels"),
        std::fs::read(chained.join("labels.json")).expect("labels")
    );
    let (p, q, c) = (images(&plain), images(&again), images(&chained));
    assert_eq!(p, q, "plain synth is reproducible");
    for k in 0..3 {
        assert_ne!(p[k], c[k], "image {k} degraded");
    }
    // A chain that does nothing gives the plain bytes.
    let none = t.path().join("n");
    synth(&none, &["--chain", "none"]);
    assert_eq!(images(&none), p);
    let o = itertag()
        .args(["synth", "--chain", "hot=2"])
        .arg("--config")
        .arg(common::repo().join("configs/knuckle.json"))
        .arg("--out")
        .arg(t.path().join("bad"))
        .output()
        .expect("run");
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("`hot`"), "{}", stderr(&o));
}

#[test]
fn the_help_explains_every_key_of_the_spec() {
    let o = run(itertag().args(["degrade", "--help"]));
    let text = String::from_utf8_lossy(&o.stdout);
    for key in KEYS {
        assert!(
            text.contains(&format!("  {key} ")),
            "--help lacks {key}: {text}"
        );
    }
    assert!(text.contains("tests/fixtures/four_dots_video"), "{text}");
}

/// The keys of the spec (the chain crate's `spec::KEYS`; the binary's tests
/// do not link it).
const KEYS: &[&str] = &[
    "defocus",
    "gain",
    "offset",
    "noise",
    "shot",
    "hot",
    "speckle",
    "interlace",
    "downscale",
    "jpeg",
];
