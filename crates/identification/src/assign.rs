//! The paper's assignment rule solved exactly: give each detected mark a
//! distinct id so that the summed probability is largest. The paper scores
//! every permutation; the Hungarian algorithm (Kuhn-Munkres, here the
//! shortest-augmenting-path form with potentials, `O(M^2 N)`) finds the
//! same optimum for `M <= N` marks without enumerating `N! / (N - M)!`
//! permutations.

use nalgebra::DMatrix;

/// Costs beyond this magnitude (and NaN, as the largest) are clamped, so
/// the potentials stay finite and the search always ends.
const COST_LIMIT: f64 = 1e12;

/// For a cost matrix with `rows <= cols`, the column assigned to each row
/// (all distinct) minimising the total cost. Non-finite costs are clamped
/// to `[-1e12, 1e12]` (NaN counts as the largest): with NaN the search
/// would never end (found by fuzzing).
pub fn min_cost_assignment(cost: &DMatrix<f64>) -> Vec<usize> {
    let cost = cost.map(|c| {
        if c.is_nan() {
            COST_LIMIT
        } else {
            c.clamp(-COST_LIMIT, COST_LIMIT)
        }
    });
    let (n, m) = cost.shape();
    assert!(n <= m, "min_cost_assignment needs rows <= cols");
    if n == 0 {
        return Vec::new();
    }
    // 1-based arrays as in the classical formulation; column 0 is a sentinel.
    let mut u = vec![0.0; n + 1];
    let mut v = vec![0.0; m + 1];
    let mut owner = vec![0usize; m + 1]; // row assigned to column j
    let mut way = vec![0usize; m + 1];
    for i in 1..=n {
        owner[0] = i;
        let mut j0 = 0;
        let mut min_v = vec![f64::INFINITY; m + 1];
        let mut used = vec![false; m + 1];
        loop {
            used[j0] = true;
            let i0 = owner[j0];
            let mut delta = f64::INFINITY;
            let mut j1 = 0;
            for j in 1..=m {
                if !used[j] {
                    let cur = cost[(i0 - 1, j - 1)] - u[i0] - v[j];
                    if cur < min_v[j] {
                        min_v[j] = cur;
                        way[j] = j0;
                    }
                    if min_v[j] < delta {
                        delta = min_v[j];
                        j1 = j;
                    }
                }
            }
            for j in 0..=m {
                if used[j] {
                    u[owner[j]] += delta;
                    v[j] -= delta;
                } else {
                    min_v[j] -= delta;
                }
            }
            j0 = j1;
            // With finite costs some free column is always found (j1 > 0).
            if owner[j0] == 0 || j1 == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            owner[j0] = owner[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut result = vec![0usize; n];
    for j in 1..=m {
        if owner[j] != 0 {
            result[owner[j] - 1] = j - 1;
        }
    }
    result
}

/// The assignment of rows to distinct columns maximising the summed
/// `score` (e.g. probabilities), with its total.
pub fn max_score_assignment(score: &DMatrix<f64>) -> (Vec<usize>, f64) {
    let cols = min_cost_assignment(&score.map(|s| -s));
    let total = cols.iter().enumerate().map(|(r, &c)| score[(r, c)]).sum();
    (cols, total)
}

/// The `k` best assignments of rows to distinct columns by summed
/// `score`, best first (Murty's partitioning: each further solution is the
/// best of the subproblems that keep a prefix of a found solution and
/// forbid its next choice). Scores must be finite; fewer than `k` come back
/// when there are fewer injective maps.
pub fn k_best_assignments(score: &DMatrix<f64>, k: usize) -> Vec<(Vec<usize>, f64)> {
    let (rows, cols) = score.shape();
    if k == 0 || rows > cols {
        return Vec::new();
    }
    // Entries outside a subproblem get this score: no feasible solution
    // uses them, and one that must is infeasible.
    const BANNED: f64 = -1e9;
    let solve = |fixed: &[usize], banned: &[(usize, usize)]| -> Option<(Vec<usize>, f64)> {
        let mut m = score.clone();
        for (r, &c) in fixed.iter().enumerate() {
            for j in 0..cols {
                if j != c {
                    m[(r, j)] = BANNED;
                }
            }
            for i in fixed.len()..rows {
                m[(i, c)] = BANNED;
            }
        }
        for &(r, c) in banned {
            m[(r, c)] = BANNED;
        }
        let (assignment, _) = max_score_assignment(&m);
        if assignment
            .iter()
            .enumerate()
            .any(|(r, &c)| m[(r, c)] <= BANNED)
        {
            return None;
        }
        let total = assignment
            .iter()
            .enumerate()
            .map(|(r, &c)| score[(r, c)])
            .sum();
        Some((assignment, total))
    };
    // A subproblem: fixed prefix, banned entries, and its best solution.
    type Node = (Vec<usize>, Vec<(usize, usize)>, Vec<usize>, f64);
    let mut open: Vec<Node> = Vec::new();
    if let Some((a, t)) = solve(&[], &[]) {
        open.push((Vec::new(), Vec::new(), a, t));
    }
    let mut out = Vec::new();
    while out.len() < k {
        let Some(best) = (0..open.len()).max_by(|&a, &b| open[a].3.total_cmp(&open[b].3)) else {
            break;
        };
        let (fixed, banned, assignment, total) = open.swap_remove(best);
        out.push((assignment.clone(), total));
        if out.len() == k {
            break;
        }
        for i in fixed.len()..rows {
            let prefix: Vec<usize> = assignment[..i].to_vec();
            let mut ban: Vec<(usize, usize)> =
                banned.iter().copied().filter(|&(r, _)| r >= i).collect();
            ban.push((i, assignment[i]));
            if let Some((a, t)) = solve(&prefix, &ban) {
                open.push((prefix, ban, a, t));
            }
        }
    }
    out
}

/// Brute force over all injective maps rows -> columns (for tests and tiny
/// problems): the best total score.
pub fn brute_force_best(score: &DMatrix<f64>) -> f64 {
    fn go(score: &DMatrix<f64>, row: usize, used: &mut Vec<bool>, acc: f64, best: &mut f64) {
        if row == score.nrows() {
            *best = best.max(acc);
            return;
        }
        for c in 0..score.ncols() {
            if !used[c] {
                used[c] = true;
                go(score, row + 1, used, acc + score[(row, c)], best);
                used[c] = false;
            }
        }
    }
    let mut best = f64::NEG_INFINITY;
    go(score, 0, &mut vec![false; score.ncols()], 0.0, &mut best);
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use itertag_core::Rng;

    #[test]
    fn non_finite_scores_end_with_distinct_columns() {
        // NaN made the search loop forever before the clamp (found by fuzzing).
        let score = DMatrix::from_row_slice(
            3,
            4,
            &[
                f64::NAN,
                0.2,
                f64::INFINITY,
                0.1, //
                0.5,
                f64::NAN,
                0.3,
                f64::NEG_INFINITY, //
                f64::NAN,
                f64::NAN,
                f64::NAN,
                f64::NAN,
            ],
        );
        let (cols, _) = max_score_assignment(&score);
        let mut sorted = cols.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), 3, "{cols:?}");
        assert_eq!(cols[0], 2, "the infinite score wins its row");
    }

    #[test]
    fn k_best_equals_sorted_enumeration() {
        fn all(
            score: &DMatrix<f64>,
            row: usize,
            used: &mut Vec<bool>,
            acc: f64,
            out: &mut Vec<f64>,
        ) {
            if row == score.nrows() {
                out.push(acc);
                return;
            }
            for c in 0..score.ncols() {
                if !used[c] {
                    used[c] = true;
                    all(score, row + 1, used, acc + score[(row, c)], out);
                    used[c] = false;
                }
            }
        }
        let mut rng = Rng::new(5);
        for trial in 0..200 {
            let cols = 2 + trial % 5;
            let rows = 1 + rng.below(cols);
            let score = DMatrix::from_fn(rows, cols, |_, _| rng.uniform());
            let mut totals = Vec::new();
            all(&score, 0, &mut vec![false; cols], 0.0, &mut totals);
            totals.sort_by(|a, b| b.total_cmp(a));
            let k = 1 + rng.below(8);
            let got = k_best_assignments(&score, k);
            assert_eq!(got.len(), k.min(totals.len()), "trial {trial}");
            let mut seen = std::collections::BTreeSet::new();
            for (i, (a, t)) in got.iter().enumerate() {
                assert!(
                    (t - totals[i]).abs() < 1e-9,
                    "trial {trial} rank {i}: {t} vs {}",
                    totals[i]
                );
                let mut d = a.clone();
                d.sort_unstable();
                d.dedup();
                assert_eq!(d.len(), rows, "distinct columns");
                assert!(seen.insert(a.clone()), "each assignment once");
            }
        }
    }

    #[test]
    fn equals_brute_force_for_up_to_seven_marks() {
        let mut rng = Rng::new(11);
        for trial in 0..600 {
            let cols = 2 + trial % 6; // 2..=7 ids
            let rows = 1 + rng.below(cols); // 1..=cols detections
            let score = DMatrix::from_fn(rows, cols, |_, _| {
                // Softmax-like rows with ties now and then.
                if rng.chance(0.1) { 0.5 } else { rng.uniform() }
            });
            let (assignment, total) = max_score_assignment(&score);
            let mut seen = vec![false; cols];
            for &c in &assignment {
                assert!(!seen[c], "column used twice");
                seen[c] = true;
            }
            let best = brute_force_best(&score);
            assert!(
                (total - best).abs() < 1e-9,
                "trial {trial}: {total} vs {best}"
            );
        }
    }

    #[test]
    fn paper_figure_3_example() {
        // Columns of the paper's Figure 3 are marks; rows are classes.
        let fig = DMatrix::from_row_slice(
            5,
            5,
            &[
                0.2080, 0.2080, 0.0000, 0.0032, 0.0004, //
                0.1983, 0.1983, 0.0001, 0.9968, 0.0055, //
                0.1414, 0.1414, 0.0000, 0.0000, 0.0172, //
                0.2533, 0.2533, 0.9996, 0.0000, 0.0001, //
                0.1990, 0.1990, 0.0002, 0.0000, 0.9768,
            ],
        );
        let (ids, _) = max_score_assignment(&fig.transpose());
        // The paper's proposed ids "3 1 4 2 5" (1-based); marks 1 and 2 are
        // tied, so either order of 1 and 3 is optimal.
        let one_based: Vec<usize> = ids.iter().map(|i| i + 1).collect();
        assert_eq!(&one_based[2..], &[4, 2, 5]);
        let mut first_two = [one_based[0], one_based[1]];
        first_two.sort_unstable();
        assert_eq!(first_two, [1, 3]);
    }
}
