//! The paper's published figures, printed beside ours in every report.
//! Their data are real images (knuckle, pipe flange) and the authors'
//! synthetic images (bridging link); ours are rendered. Use cases are
//! matched by constellation name.

/// Table III: true correspondence rate with mark `id` missing, per use case
/// (the paper's table has no row for mark 7 of the pipe flange).
pub fn table3(use_case: &str, id: u32) -> Option<f64> {
    let column: &[(u32, f64)] = match use_case {
        "knuckle" => &[(1, 1.0), (2, 0.92), (3, 0.75), (4, 0.95), (5, 1.0)],
        "pipe_flange" => &[
            (1, 0.73),
            (2, 0.72),
            (3, 0.80),
            (4, 0.74),
            (5, 0.93),
            (6, 0.60),
            (8, 0.44),
        ],
        "bridging_link" => &[
            (1, 0.744),
            (2, 0.768),
            (3, 0.888),
            (4, 0.652),
            (5, 0.484),
            (6, 0.284),
        ],
        _ => &[],
    };
    column.iter().find(|(i, _)| *i == id).map(|(_, v)| *v)
}

/// Table II, identification row: true identification rate over images
/// where all markers were detected.
pub fn table2_identification(use_case: &str) -> Option<f64> {
    matches!(use_case, "knuckle" | "pipe_flange" | "bridging_link").then_some(1.0)
}
