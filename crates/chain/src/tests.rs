//! Each effect checked against what it models.

use itertag_core::{GrayImage, Rng};

use crate::{Augmentation, Chain, ChainError, encode_image, spec};

/// A flat image.
fn flat(width: usize, height: usize, level: u8) -> GrayImage {
    GrayImage::new(width, height, vec![level; width * height]).expect("size")
}

/// A textured image: a smooth gradient, a checkerboard of 5 px squares and
/// a few sharp dots, so that JPEG has something to lose.
fn textured(width: usize, height: usize) -> GrayImage {
    let mut pixels = Vec::with_capacity(width * height);
    for y in 0..height {
        for x in 0..width {
            let gradient = (x * 80 / width + y * 40 / height) as u8;
            let check = if (x / 5 + y / 5) % 2 == 0 { 60 } else { 0 };
            let dot = if x % 17 == 3 && y % 13 == 7 { 75 } else { 0 };
            pixels.push(gradient + check + dot);
        }
    }
    GrayImage::new(width, height, pixels).expect("size")
}

fn chain(text: &str) -> Chain {
    Chain::parse(text).expect("valid spec")
}

fn count(image: &GrayImage, level: u8) -> usize {
    image.pixels().iter().filter(|&&p| p == level).count()
}

#[test]
fn the_default_chain_returns_the_same_bytes() {
    let image = textured(64, 48);
    let out = Chain::default().apply(&image, 3).expect("apply");
    assert_eq!(out, image);
    assert!(Chain::default().is_identity());
    assert_eq!(Chain::default().to_string(), "none");
    assert_eq!(Chain::parse("none").expect("none"), Chain::default());
    assert_eq!(Chain::parse("").expect("empty"), Chain::default());
    // Neutral values of every effect change nothing either.
    let neutral = Chain {
        defocus_px: 0.0,
        gain: 1.0,
        ..Chain::default()
    };
    assert_eq!(neutral.apply(&image, 9).expect("apply"), image);
}

#[test]
fn gain_and_offset_map_a_flat_image_and_clip() {
    let image = flat(20, 10, 100);
    let out = chain("gain=0.45,offset=5").apply(&image, 1).expect("apply");
    assert!(out.pixels().iter().all(|&p| p == 50), "100 * 0.45 + 5 = 50");
    let out = chain("gain=3").apply(&image, 1).expect("apply");
    assert!(out.pixels().iter().all(|&p| p == 255), "clipped at 255");
    let out = chain("offset=-120").apply(&image, 1).expect("apply");
    assert!(out.pixels().iter().all(|&p| p == 0), "clipped at 0");
}

#[test]
fn noise_has_the_requested_sigma_and_shot_noise_grows_with_the_signal() {
    let sigma_of = |image: &GrayImage, spec: &str| {
        let out = chain(spec).apply(image, 4).expect("apply");
        let n = out.pixels().len() as f64;
        let mean = out.pixels().iter().map(|&p| f64::from(p)).sum::<f64>() / n;
        let var = out
            .pixels()
            .iter()
            .map(|&p| (f64::from(p) - mean).powi(2))
            .sum::<f64>()
            / n;
        (mean, var.sqrt())
    };
    let (mean, sigma) = sigma_of(&flat(200, 200, 128), "noise=4");
    assert!((mean - 128.0).abs() < 0.1, "{mean}");
    // Rounding adds 1/12 of a grey level squared.
    assert!(
        (sigma - (16.0f64 + 1.0 / 12.0).sqrt()).abs() < 0.1,
        "{sigma}"
    );
    let (_, dark) = sigma_of(&flat(200, 200, 20), "shot=0.5");
    let (_, bright) = sigma_of(&flat(200, 200, 200), "shot=0.5");
    assert!((dark - 10.0f64.sqrt()).abs() < 0.2, "{dark}");
    assert!((bright - 10.0).abs() < 0.3, "{bright}");
}

#[test]
fn hot_pixels_are_single_pixels_at_the_requested_fraction_and_fixed() {
    let image = flat(400, 250, 10);
    let fraction = 2e-3;
    let a = chain("hot=2e-3").apply(&image, 1).expect("apply");
    let expected = fraction * 100_000.0;
    let found = count(&a, 255) as f64;
    // Binomial: sigma ~ sqrt(200) = 14.
    assert!((found - expected).abs() < 5.0 * expected.sqrt(), "{found}");
    // Fixed map: another frame (seed) has the same hot pixels.
    let b = chain("hot=2e-3").apply(&image, 2).expect("apply");
    assert_eq!(a, b);
    // Everything else untouched.
    assert_eq!(count(&a, 10) + count(&a, 255), 100_000);
}

#[test]
fn speckles_are_2x2_blocks_at_the_requested_fraction_fresh_per_frame() {
    let (w, h) = (400, 250);
    let image = flat(w, h, 0);
    let a = chain("speckle=5e-4").apply(&image, 1).expect("apply");
    let b = chain("speckle=5e-4").apply(&image, 2).expect("apply");
    assert_ne!(a, b, "fresh per frame");
    // Every bright pixel belongs to a 2x2 bright block.
    let px = |x: usize, y: usize| a.pixels()[y * w + x];
    for y in 0..h {
        for x in 0..w {
            if px(x, y) == 255 {
                let in_block = [(0, 0), (1, 0), (0, 1), (1, 1)].iter().any(|&(ox, oy)| {
                    x >= ox
                        && y >= oy
                        && x - ox + 1 < w
                        && y - oy + 1 < h
                        && (0..2).all(|dy| (0..2).all(|dx| px(x - ox + dx, y - oy + dy) == 255))
                });
                assert!(in_block, "({x}, {y}) is not in a 2x2 block");
            }
        }
    }
    // 50 speckles of 4 pixels, a few overlapping.
    let bright = count(&a, 255);
    assert!((150..=200).contains(&bright), "{bright}");
}

#[test]
fn interlace_combs_an_edge_by_the_shift_on_odd_rows_only() {
    let (w, h) = (100, 20);
    let mut pixels = vec![0u8; w * h];
    for y in 0..h {
        for x in 50..w {
            pixels[y * w + x] = 200;
        }
    }
    let image = GrayImage::new(w, h, pixels).expect("size");
    let out = chain("interlace=3").apply(&image, 1).expect("apply");
    let edge = |y: usize| (0..w).find(|&x| out.pixels()[y * w + x] > 100);
    for y in 0..h {
        let row = &out.pixels()[y * w..(y + 1) * w];
        if y % 2 == 0 {
            assert_eq!(row, &image.pixels()[y * w..(y + 1) * w], "even row {y}");
        } else {
            assert_eq!(edge(y), Some(53), "odd row {y}");
        }
    }
    // A half-pixel shift: the edge pixel of an odd row is half way.
    let out = chain("interlace=0.5").apply(&image, 1).expect("apply");
    assert_eq!(out.pixels()[w + 50], 100);
    assert_eq!(out.pixels()[w + 49], 0);
    assert_eq!(out.pixels()[w + 51], 200);
}

#[test]
fn defocus_spreads_a_point_over_a_disk_of_the_radius_and_keeps_the_mean() {
    let (w, h) = (41, 41);
    let mut pixels = vec![0u8; w * h];
    pixels[20 * w + 20] = 255;
    let image = GrayImage::new(w, h, pixels).expect("size");
    let radius = 4.0;
    let out = chain("defocus=4").apply(&image, 1).expect("apply");
    let mut lit = 0;
    let mut sum = 0u32;
    for y in 0..h {
        for x in 0..w {
            let p = out.pixels()[y * w + x];
            sum += u32::from(p);
            let r = ((x as f64 - 20.0).powi(2) + (y as f64 - 20.0).powi(2)).sqrt();
            if p > 0 {
                lit += 1;
                assert!(r <= radius + 0.75, "lit at r = {r}");
            }
            if r <= radius - 0.75 {
                assert!(p > 0, "dark inside the disk at r = {r}");
            }
        }
    }
    let area = std::f64::consts::PI * radius * radius;
    assert!((f64::from(lit) - area).abs() < 0.25 * area, "{lit} px lit");
    // The mean stays up to the rounding of each lit pixel.
    assert!(
        (f64::from(sum) - 255.0).abs() <= 0.5 * f64::from(lit),
        "{sum}"
    );
    // A flat image stays flat.
    let flat_image = flat(30, 30, 77);
    assert_eq!(
        chain("defocus=2.5").apply(&flat_image, 1).expect("apply"),
        flat_image
    );
}

#[test]
fn jpeg_changes_texture_at_low_quality_and_little_at_100() {
    let image = textured(96, 64);
    let low = chain("jpeg=10").apply(&image, 1).expect("apply");
    assert_eq!((low.width(), low.height()), (96, 64));
    let diff = |a: &GrayImage| {
        a.pixels()
            .iter()
            .zip(image.pixels())
            .map(|(&p, &q)| i32::from(p).abs_diff(i32::from(q)))
            .collect::<Vec<_>>()
    };
    let mean_low = diff(&low).iter().sum::<u32>() as f64 / low.pixels().len() as f64;
    assert!(mean_low > 2.0, "quality 10 changed the image by {mean_low}");
    let high = chain("jpeg=100").apply(&image, 1).expect("apply");
    let max_high = diff(&high).into_iter().max().unwrap_or(0);
    assert!(max_high <= 4, "quality 100 changed a pixel by {max_high}");
    // Deterministic: no seed involved.
    assert_eq!(chain("jpeg=10").apply(&image, 2).expect("apply"), low);
}

#[test]
fn downscale_keeps_the_size_and_softens_edges() {
    let image = textured(96, 64);
    let out = chain("downscale=2").apply(&image, 1).expect("apply");
    assert_eq!((out.width(), out.height()), (96, 64));
    assert_ne!(out, image);
    let out = chain("downscale=1").apply(&image, 1).expect("apply");
    assert_eq!(out, image);
}

#[test]
fn same_seed_same_bytes_other_seed_other_bytes() {
    let image = textured(80, 60);
    let full =
        chain("defocus=1.5,gain=0.45,offset=5,noise=3,hot=2e-4,speckle=1e-3,interlace=1.5,jpeg=35");
    let a = full.apply(&image, 11).expect("apply");
    assert_eq!(a, full.apply(&image, 11).expect("apply"));
    assert_ne!(a, full.apply(&image, 12).expect("apply"));
    assert_ne!(a, image);
    // Deterministic effects do not depend on the seed.
    let fixed = chain("defocus=1.5,gain=0.7,interlace=1,jpeg=50");
    assert_eq!(
        fixed.apply(&image, 1).expect("apply"),
        fixed.apply(&image, 2).expect("apply")
    );
}

#[test]
fn the_text_form_round_trips_and_names_bad_keys() {
    let text = "defocus=1.5,gain=0.45,offset=5,noise=3,shot=0.2,hot=0.0002,speckle=0.0001,interlace=1.5,downscale=2,jpeg=35";
    let c = chain(text);
    assert_eq!(c.to_string(), text);
    assert_eq!(chain(&c.to_string()), c);
    let short =
        chain("gain=0.45,offset=5,noise=3,hot=2e-4,speckle=1e-4,defocus=1.5,interlace=1.5,jpeg=35");
    assert_eq!(chain(&short.to_string()), short);
    assert_eq!(short.hot_pixels, 2e-4);
    assert_eq!(chain(" gain = 2 , jpeg=90 ").gain, 2.0);
    let err = |text: &str| Chain::parse(text).expect_err(text).to_string();
    let e = err("gain=0.5,blur=2");
    assert!(
        e.contains("`blur`") && e.contains("known keys") && e.contains("defocus"),
        "{e}"
    );
    let e = err("gain");
    assert!(e.contains("`gain`") && e.contains("no `=`"), "{e}");
    let e = err("noise=loud");
    assert!(
        e.contains("`noise`") && e.contains("a number") && e.contains("loud"),
        "{e}"
    );
    let e = err("jpeg=101");
    assert!(e.contains("`jpeg`") && e.contains("1 to 100"), "{e}");
    let e = err("jpeg=35.5");
    assert!(e.contains("`jpeg`"), "{e}");
    let e = err("gain=1,gain=2");
    assert!(e.contains("twice"), "{e}");
    let e = err("noise=nan");
    assert!(e.contains("`noise`"), "{e}");
    // Every key of the table is read.
    for (key, _) in spec::KEYS {
        let value = if *key == "jpeg" || *key == "downscale" {
            "2"
        } else {
            "0.5"
        };
        Chain::parse(&format!("{key}={value}")).expect(key);
    }
}

#[test]
fn validation_names_the_field_and_the_expectation() {
    let bad = |c: Chain, key: &str, expected: &str| {
        let e = c.validate().expect_err(key);
        let ChainError::Field { key: k, .. } = &e else {
            panic!("{e}");
        };
        assert_eq!(*k, key);
        let text = e.to_string();
        assert!(text.contains(expected), "{text}");
        // apply refuses the same way.
        let image = flat(4, 4, 1);
        assert!(c.apply(&image, 1).is_err());
    };
    let d = Chain::default;
    bad(
        Chain {
            defocus_px: -1.0,
            ..d()
        },
        "defocus",
        "[0, 32]",
    );
    bad(
        Chain {
            defocus_px: f64::NAN,
            ..d()
        },
        "defocus",
        "a number",
    );
    bad(Chain { gain: 0.0, ..d() }, "gain", "above 0");
    bad(Chain { gain: -2.0, ..d() }, "gain", "above 0");
    bad(
        Chain {
            noise_sigma: f64::NAN,
            ..d()
        },
        "noise",
        "a number",
    );
    bad(
        Chain {
            noise_sigma: -1.0,
            ..d()
        },
        "noise",
        "[0, 255]",
    );
    bad(
        Chain {
            hot_pixels: 1.5,
            ..d()
        },
        "hot",
        "[0, 1]",
    );
    bad(
        Chain {
            speckles: -0.1,
            ..d()
        },
        "speckle",
        "[0, 1]",
    );
    bad(
        Chain {
            offset: f64::INFINITY,
            ..d()
        },
        "offset",
        "a number",
    );
    bad(
        Chain {
            downscale: 0.5,
            ..d()
        },
        "downscale",
        "[1, 16]",
    );
    bad(
        Chain {
            jpeg_quality: Some(0),
            ..d()
        },
        "jpeg",
        "1 to 100",
    );
    bad(
        Chain {
            jpeg_quality: Some(101),
            ..d()
        },
        "jpeg",
        "1 to 100",
    );
    let e = Chain::parse("hot=2").expect_err("range").to_string();
    assert!(e.contains("`hot`") && e.contains("[0, 1]"), "{e}");
}

#[test]
fn the_serde_form_uses_the_field_names_and_defaults() {
    let c: Chain = serde_json::from_str(r#"{"gain": 0.5, "jpeg_quality": 40}"#).expect("json");
    assert_eq!(c, chain("gain=0.5,jpeg=40"));
    assert!(serde_json::from_str::<Chain>(r#"{"gian": 0.5}"#).is_err());
    let a: Augmentation = serde_json::from_str("{}").expect("json");
    assert_eq!(a, Augmentation::default());
}

#[test]
fn augmentation_draws_cover_the_documented_ranges() {
    let aug = Augmentation::default();
    aug.validate().expect("defaults valid");
    let mut rng = Rng::new(5);
    let draws: Vec<Chain> = (0..2000).map(|_| aug.draw(&mut rng)).collect();
    for c in &draws {
        c.validate().expect("a drawn chain is valid");
        assert!((0.35..=1.6).contains(&c.gain), "{c}");
        assert!((-20.0..=20.0).contains(&c.offset));
        assert!((0.0..=6.0).contains(&c.noise_sigma));
        assert!((0.0..=5e-4).contains(&c.hot_pixels));
        assert!((0.0..=5e-4).contains(&c.speckles));
        assert!((0.0..=2.0).contains(&c.defocus_px));
        assert!((0.0..=2.0).contains(&c.interlace_px));
        assert!(c.jpeg_quality.is_none_or(|q| (25..=95).contains(&q)));
        assert_eq!(c.shot_noise, 0.0);
        assert_eq!(c.downscale, 1.0);
    }
    let share = |f: &dyn Fn(&Chain) -> bool| {
        draws.iter().filter(|c| f(c)).count() as f64 / draws.len() as f64
    };
    assert!((share(&|c| c.interlace_px == 0.0) - 0.5).abs() < 0.05);
    assert!((share(&|c| c.jpeg_quality.is_none()) - 0.5).abs() < 0.05);
    // Log-uniform gain: half the draws below the geometric mean.
    let geometric = (0.35f64 * 1.6).sqrt();
    assert!((share(&|c| c.gain < geometric) - 0.5).abs() < 0.05);
    assert!(share(&|c| c.jpeg_quality == Some(25)) > 0.0);
    assert!(share(&|c| c.jpeg_quality == Some(95)) > 0.0);
    // Same generator state, same draws.
    let mut again = Rng::new(5);
    assert_eq!(aug.draw(&mut again), draws[0]);
    let bad = Augmentation {
        gain: [2.0, 1.0],
        ..Augmentation::default()
    };
    assert!(
        bad.validate()
            .expect_err("order")
            .to_string()
            .contains("gain")
    );
    let bad = Augmentation {
        jpeg_quality: [0, 50],
        ..Augmentation::default()
    };
    assert!(bad.validate().is_err());
}

#[test]
fn images_encode_in_the_format_of_their_name() {
    let image = textured(32, 16);
    let png = encode_image(&image, "png").expect("png");
    assert!(png.starts_with(b"\x89PNG"));
    let jpg = encode_image(&image, "JPG").expect("jpg");
    assert!(jpg.starts_with(&[0xff, 0xd8]));
    let e = encode_image(&image, "bmp").expect_err("bmp").to_string();
    assert!(e.contains(".bmp") && e.contains(".png"), "{e}");
}
