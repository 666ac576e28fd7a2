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

/// Table II of the paper for a use case: candidate detection rate, false
/// candidate rate, filter true positive rate, filter false positive rate,
/// true identification rate, full pipeline detection rate.
pub fn table2(use_case: &str) -> Option<[f64; 6]> {
    match use_case {
        "knuckle" => Some([0.99, 0.13, 1.0, 0.02, 1.0, 0.95]),
        "pipe_flange" => Some([0.95, 0.74, 0.98, 0.03, 1.0, 0.65]),
        "bridging_link" => Some([1.0, 0.05, 1.0, 0.0, 1.0, 1.0]),
        _ => None,
    }
}

/// Tables IV and V of the paper (knuckle and pipe flange only): for each of
/// `e_t, e_x, e_y, e_z, e_R, e_a, e_b, e_c`, accuracy mean and maximum,
/// precision mean and maximum (mm and degrees).
pub fn tables45(use_case: &str) -> Option<[[f64; 4]; 8]> {
    match use_case {
        "knuckle" => Some([
            [1.26, 2.50, 0.71, 1.55],
            [0.81, 2.30, 0.49, 1.53],
            [0.89, 1.62, 0.43, 1.49],
            [2.25, 6.48, 2.09, 5.48],
            [1.84, 4.04, 0.53, 2.20],
            [1.51, 3.83, 0.60, 2.32],
            [0.91, 1.32, 0.18, 0.50],
            [0.25, 0.98, 0.17, 0.73],
        ]),
        "pipe_flange" => Some([
            [0.82, 1.44, 0.26, 0.64],
            [0.56, 1.12, 0.17, 0.55],
            [0.57, 0.95, 0.16, 0.46],
            [0.22, 0.53, 0.22, 0.55],
            [1.50, 1.67, 0.05, 0.17],
            [0.29, 0.54, 0.10, 0.24],
            [0.12, 0.37, 0.06, 0.25],
            [1.46, 1.63, 0.05, 0.16],
        ]),
        _ => None,
    }
}
