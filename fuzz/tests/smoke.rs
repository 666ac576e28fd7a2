//! The fuzz bodies on stable: seeded mutations of real files (configs, a
//! bundle's filter, identifier and index, a dataset's labels) and random
//! point sets. Any panic fails the test. With `ITERTAG_FUZZ_SEEDS=DIR` the
//! seeds are also written to `DIR/<target>/` as a corpus for `cargo fuzz`.

use std::path::Path;

use itertag_core::Rng;
use itertag_fuzz as fuzz;

const WEIRD: [&str; 12] = [
    "NaN",
    "1e999",
    "-1e999",
    "-0",
    "null",
    "[]",
    "{}",
    "\"x\"",
    "0",
    "-1",
    "4294967296",
    "true",
];

/// One mutation of `seed`: flip, cut, splice, or replace a token.
fn mutate(seed: &[u8], rng: &mut Rng) -> Vec<u8> {
    let mut out = seed.to_vec();
    if out.is_empty() {
        return b"{".to_vec();
    }
    match rng.below(5) {
        0 => {
            for _ in 0..1 + rng.below(4) {
                let i = rng.below(out.len());
                out[i] ^= 1 << rng.below(8);
            }
        }
        1 => out.truncate(rng.below(out.len())),
        2 => {
            let (a, b) = (rng.below(out.len()), rng.below(out.len()));
            let (a, b) = (a.min(b), a.max(b));
            let piece = out[a..b].to_vec();
            let at = rng.below(out.len());
            out.splice(at..at, piece);
        }
        _ => {
            // Replace a number or literal with a weird token.
            let starts: Vec<usize> = (0..out.len())
                .filter(|&i| out[i].is_ascii_digit() || out[i] == b'"' || out[i] == b'[')
                .collect();
            if let Some(&i) = starts.get(rng.below(starts.len().max(1))) {
                let mut j = i + 1;
                while j < out.len() && (out[j].is_ascii_alphanumeric() || b".-+e".contains(&out[j]))
                {
                    j += 1;
                }
                let token = WEIRD[rng.below(WEIRD.len())].as_bytes();
                out.splice(i..j, token.iter().copied());
            }
        }
    }
    out
}

fn run(name: &str, seeds: &[Vec<u8>], mutations: usize, body: fn(&[u8]), seed: u64) {
    if let Some(dir) = std::env::var_os("ITERTAG_FUZZ_SEEDS") {
        let dir = Path::new(&dir).join(name);
        std::fs::create_dir_all(&dir).expect("corpus folder");
        for (i, s) in seeds.iter().enumerate() {
            std::fs::write(dir.join(format!("seed-{i}")), s).expect("seed");
        }
    }
    let mut rng = Rng::new(seed);
    for s in seeds {
        body(s);
    }
    for k in 0..mutations {
        let s = &seeds[k % seeds.len()];
        let mut input = mutate(s, &mut rng);
        if rng.below(3) == 0 {
            input = mutate(&input, &mut rng);
        }
        body(&input);
    }
}

fn configs() -> Vec<Vec<u8>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    ["knuckle", "pipe_flange", "bridging_link"]
        .iter()
        .map(|n| std::fs::read(dir.join(format!("{n}.json"))).expect("config"))
        .collect()
}

#[test]
fn config_loader_survives_mutated_configs() {
    run("config_json", &configs(), 1500, fuzz::config_json, 1);
}

#[test]
fn model_loaders_survive_mutated_models() {
    let f = fuzz::fixture();
    let read = |name: &str| std::fs::read(f.bundle_dir.join(name)).expect("bundle file");
    let seeds: Vec<Vec<u8>> = [
        (0u8, read("filter.json")),
        (1u8, read("identifier.json")),
        (3u8, read("model.json")),
    ]
    .into_iter()
    .map(|(tag, body)| {
        let mut s = vec![tag];
        s.extend(body);
        s
    })
    .collect();
    run("model_json", &seeds, 300, fuzz::model_json, 2);
}

#[test]
fn dataset_loader_survives_mutated_labels() {
    let labels = r#"{
  "format": "itertag-dataset/1",
  "constellation": "constellation.json",
  "images": [
    {"file": "images/000001.png", "split": "train",
     "pose": {"rvec": [3.0, 0.1, 0.2], "tvec": [1.0, -2.0, 700.0]}, "pose_group": 3,
     "markers": [
       {"id": 1, "x": 301.2, "y": 188.7, "visible": true},
       {"id": 2, "x": 340.0, "y": 201.5, "visible": false},
       {"id": 3, "x": null, "y": null, "visible": false},
       {"id": 4, "x": 10.0, "y": 20.0, "visible": true},
       {"id": 5, "x": 11.0, "y": 21.0, "visible": true}]},
    {"file": "images/000002.png", "pose": null, "labelled": false,
     "markers": [
       {"id": 1, "x": null, "y": null, "visible": false},
       {"id": 2, "x": null, "y": null, "visible": false},
       {"id": 3, "x": null, "y": null, "visible": false},
       {"id": 4, "x": null, "y": null, "visible": false},
       {"id": 5, "x": null, "y": null, "visible": false}]}
  ]
}"#;
    run(
        "dataset_json",
        &[labels.as_bytes().to_vec()],
        1500,
        fuzz::dataset_json,
        3,
    );
}

#[test]
fn identification_survives_arbitrary_point_sets() {
    let mut rng = Rng::new(4);
    let mut seeds = vec![Vec::new(), vec![0], vec![1; 17]];
    for n in [2usize, 3, 4, 5, 6, 9, 40] {
        for mode in [0u8, 1] {
            let mut s = vec![mode];
            for _ in 0..n * 16 {
                s.push(rng.below(256) as u8);
            }
            seeds.push(s);
        }
    }
    // Coincident points and NaN bits.
    let mut same = vec![0u8];
    for _ in 0..5 {
        same.extend([7u8; 16]);
    }
    seeds.push(same);
    let mut nan = vec![1u8];
    for _ in 0..5 {
        nan.extend(f64::NAN.to_le_bytes());
        nan.extend(f64::INFINITY.to_le_bytes());
    }
    seeds.push(nan);
    run("identify_points", &seeds, 400, fuzz::identify_points, 5);
}

#[test]
fn inputs_that_once_crashed_stay_fixed() {
    // fuzz/regressions/<target>-<what>: crashes libFuzzer found, kept.
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("regressions");
    let mut seen = 0;
    for entry in std::fs::read_dir(&dir)
        .expect("regressions folder")
        .flatten()
    {
        let name = entry.file_name().to_string_lossy().into_owned();
        let data = std::fs::read(entry.path()).expect("read");
        let body: fn(&[u8]) = match name.split('-').next() {
            Some("config_json") => fuzz::config_json,
            Some("model_json") => fuzz::model_json,
            Some("dataset_json") => fuzz::dataset_json,
            Some("identify_points") => fuzz::identify_points,
            _ => panic!("{name}: name it <target>-<what>"),
        };
        body(&data);
        seen += 1;
    }
    assert!(seen > 0, "no regression inputs in {}", dir.display());
}
