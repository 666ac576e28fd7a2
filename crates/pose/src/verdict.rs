//! `itertag lint`'s words: the margin table and the verdict on a layout,
//! from a [`LintReport`]. The C ABI, the label tool and the command line
//! print the same lines.

use crate::ambiguity::{LintReport, REFINE_FACTOR};
use crate::symmetry::Symmetry;

/// A best alternative within this many ambiguity tolerances of a view
/// with every mark seen makes the layout near-symmetric.
pub const NEAR_SYMMETRIC_FACTOR: f64 = 3.0;

/// A margin in pixels, or the note that no alternative came within the
/// search's reach ([`REFINE_FACTOR`] tolerances).
pub fn format_margin(v: Option<f64>) -> String {
    v.map_or_else(
        || format!("none within {REFINE_FACTOR:.0}x tolerance"),
        |v| format!("{v:.2} px"),
    )
}

/// The margin table (Markdown): a row for every mark seen, each single
/// mark and each pair missing, with the views, the ambiguous share and
/// the smallest and median margins.
pub fn margin_table(report: &LintReport) -> String {
    let mut s = String::from(
        "| missing | views | ambiguous | smallest margin | median margin |\n|---|---|---|---|---|\n",
    );
    for row in &report.rows {
        let missing = if row.missing.is_empty() {
            "none".to_string()
        } else {
            row.missing
                .iter()
                .map(|i| format!("#{i}"))
                .collect::<Vec<_>>()
                .join(" + ")
        };
        s.push_str(&format!(
            "| {missing} | {} | {} ({:.1}%) | {} | {} |\n",
            row.views,
            row.ambiguous,
            100.0 * row.ambiguous_fraction(),
            format_margin(row.min_margin_px),
            format_margin(row.median_margin_px)
        ));
    }
    s
}

/// The lint's verdict, a line each: every mark seen, one and two missing,
/// and the layout's symmetries (a best alternative within
/// [`NEAR_SYMMETRIC_FACTOR`] times the report's ambiguity tolerance is
/// near-symmetric).
pub fn verdict(report: &LintReport) -> Vec<String> {
    let tolerance_px = report.tolerance_px;
    let mut verdict_lines = Vec::new();
    if let Some(all) = report.rows.first() {
        if all.ambiguous > 0 {
            verdict_lines.push(format!(
                "WARNING: ambiguous with every mark seen in {:.1}% of views: the layout is (nearly) symmetric; move a mark",
                100.0 * all.ambiguous_fraction()
            ));
        } else if all
            .min_margin_px
            .is_some_and(|m| m < NEAR_SYMMETRIC_FACTOR * tolerance_px)
        {
            verdict_lines.push(format!(
                "WARNING: near-symmetric: with every mark seen the best alternative comes within {}",
                format_margin(all.min_margin_px)
            ));
        } else {
            verdict_lines.push(format!(
                "every mark seen: unambiguous (smallest margin {})",
                format_margin(all.min_margin_px)
            ));
        }
    }
    for size in [1, 2] {
        let rows: Vec<_> = report
            .rows
            .iter()
            .filter(|r| r.missing.len() == size)
            .collect();
        if rows.is_empty() {
            verdict_lines.push(format!(
                "{size} missing: not checked (fewer than 4 marks would remain)"
            ));
            continue;
        }
        let bad: Vec<_> = rows.iter().filter(|r| r.ambiguous > 0).collect();
        let what = if size == 1 {
            "any one missing mark"
        } else {
            "any two missing marks"
        };
        if bad.is_empty() {
            verdict_lines.push(format!("survives {what}"));
        } else {
            for r in bad {
                let ids = r
                    .missing
                    .iter()
                    .map(|i| format!("{i}"))
                    .collect::<Vec<_>>()
                    .join(" and ");
                verdict_lines.push(format!(
                    "mark{} {ids} missing: ambiguous in {:.1}% of views",
                    if size == 1 { "" } else { "s" },
                    100.0 * r.ambiguous_fraction()
                ));
            }
        }
    }
    for s in &report.symmetries {
        verdict_lines.push(format!("{}", SymmetryVerdict(s, true)));
    }
    if report.symmetries.is_empty() {
        verdict_lines.push(
            "no exact symmetry: no rotation of the part maps its marks onto each other".into(),
        );
    }
    verdict_lines
}

/// A symmetry as a lint line (also the error `itertag train` gives, then
/// without the leading verdict: `.1` false).
pub struct SymmetryVerdict<'a>(pub &'a Symmetry, pub bool);

impl std::fmt::Display for SymmetryVerdict<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = self.0;
        let [x, y, z] = s.axis;
        if self.1 {
            let head = if s.admitted_fraction > 0.0 {
                "ERROR: symmetric"
            } else {
                "symmetric, but outside the working range"
            };
            write!(f, "{head}: ")?;
        }
        write!(
            f,
            "a {:.0} degree rotation about ({x:.2}, {y:.2}, {z:.2}) of the part maps its marks onto each other (ids {} interchangeable); the working range admits the twin pose in {:.1}% of {} sampled views",
            s.angle_deg,
            s.describe_swaps(),
            100.0 * s.admitted_fraction,
            s.views
        )?;
        if s.admitted_fraction > 0.0 {
            write!(
                f,
                ": there no image can tell these ids apart. Narrow working_range.roll_deg (the range, widened by 15 degrees each side, must not reach a twin {:.0} degrees away) or move a mark to break the symmetry",
                s.angle_deg
            )?;
        }
        Ok(())
    }
}
