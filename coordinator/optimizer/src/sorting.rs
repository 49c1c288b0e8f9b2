//! Non-dominated sorting under Deb's constrained domination, and crowding distance
//! (Deb, Pratap, Agarwal, Meyarivan 2002, sections III-A, III-B and VI).

use std::cmp::Ordering;

/// Pareto dominance for minimisation: `a` is no worse everywhere and better somewhere.
pub fn dominates(a: &[f64], b: &[f64]) -> bool {
    let mut better = false;
    for (x, y) in a.iter().zip(b) {
        if x > y {
            return false;
        }
        better |= x < y;
    }
    better
}

/// Deb's constrained domination: a feasible solution beats an infeasible one; of two infeasible,
/// the smaller total violation wins; of two feasible, Pareto dominance decides.
pub fn constrained_dominates(a_f: &[f64], a_cv: f64, b_f: &[f64], b_cv: f64) -> bool {
    match (a_cv > 0.0, b_cv > 0.0) {
        (false, false) => dominates(a_f, b_f),
        (false, true) => true,
        (true, false) => false,
        (true, true) => a_cv < b_cv,
    }
}

fn lexicographic(a: &[f64], b: &[f64]) -> Ordering {
    a.iter().zip(b).map(|(x, y)| x.total_cmp(y)).find(|o| o.is_ne()).unwrap_or(Ordering::Equal)
}

/// Pareto rank (0 = first front) of every point. Two objectives take an O(N log N) path;
/// more use the efficient non-dominated sort with sequential search (Zhang et al. 2015).
pub fn non_dominated_ranks(points: &[&[f64]]) -> Vec<usize> {
    let mut ranks = vec![0; points.len()];
    if points.first().is_some_and(|p| p.len() == 2) {
        // Lexicographic order: no point can be dominated by one that comes after it.
        let mut sorted: Vec<(f64, f64, usize)> = points.iter().enumerate().map(|(i, p)| (p[0], p[1], i)).collect();
        sorted.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)).then(a.2.cmp(&b.2)));
        // Each front's last member has the front's smallest f2. "Front k dominates p" is monotone in
        // k, so a binary search over the fronts' last members finds p's front.
        let mut last: Vec<(f64, f64)> = Vec::new();
        for (f1, f2, p) in sorted {
            let k = last.partition_point(|&(g1, g2)| g2 < f2 || (g2 == f2 && g1 < f1));
            if k == last.len() {
                last.push((f1, f2));
            } else {
                last[k] = (f1, f2);
            }
            ranks[p] = k;
        }
    } else {
        let mut order: Vec<usize> = (0..points.len()).collect();
        order.sort_by(|&a, &b| lexicographic(points[a], points[b]).then(a.cmp(&b)));
        let mut fronts: Vec<Vec<usize>> = Vec::new();
        for &p in &order {
            let k = fronts
                .iter()
                .position(|front| !front.iter().rev().any(|&q| dominates(points[q], points[p])))
                .unwrap_or(fronts.len());
            if k == fronts.len() {
                fronts.push(Vec::new());
            }
            fronts[k].push(p);
            ranks[p] = k;
        }
    }
    ranks
}

/// Ranks under constrained domination: feasible points by Pareto rank, then the infeasible ones,
/// one front per distinct total violation in increasing order.
pub fn constrained_ranks(points: &[&[f64]], violations: &[f64]) -> Vec<usize> {
    let feasible: Vec<usize> = (0..points.len()).filter(|&i| violations[i] <= 0.0).collect();
    let feasible_points: Vec<&[f64]> = feasible.iter().map(|&i| points[i]).collect();
    let mut ranks = vec![0; points.len()];
    let mut n_fronts = 0;
    for (&i, r) in feasible.iter().zip(non_dominated_ranks(&feasible_points)) {
        ranks[i] = r;
        n_fronts = n_fronts.max(r + 1);
    }
    let mut infeasible: Vec<usize> = (0..points.len()).filter(|&i| violations[i] > 0.0).collect();
    infeasible.sort_by(|&a, &b| violations[a].total_cmp(&violations[b]).then(a.cmp(&b)));
    // The first infeasible front follows the feasible ones; each new violation value opens a front.
    let mut previous: Option<f64> = None;
    for i in infeasible {
        if previous.is_some_and(|v| v != violations[i]) {
            n_fronts += 1;
        }
        previous = Some(violations[i]);
        ranks[i] = n_fronts;
    }
    ranks
}

/// Crowding distance of the members of one front: boundary points get infinity; a point's
/// distance sums, per objective, the normalised gap between its neighbours in that objective.
/// Copies of a point are kept apart like any neighbours (as pymoo and Deb's code do): different
/// designs can share objective values, and zeroing copies would drop one of them.
pub fn crowding_distances(front: &[&[f64]]) -> Vec<f64> {
    let n = front.len();
    let mut distance = vec![0.0; n];
    if n <= 2 {
        return vec![f64::INFINITY; n];
    }
    let n_obj = front[0].len();
    for column in (0..n_obj).map(|obj| front.iter().map(|p| p[obj]).collect::<Vec<f64>>()) {
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| column[a].total_cmp(&column[b]).then(a.cmp(&b)));
        let (lo, hi) = (column[order[0]], column[order[n - 1]]);
        distance[order[0]] = f64::INFINITY;
        distance[order[n - 1]] = f64::INFINITY;
        let span = hi - lo;
        if !(span > 0.0 && span.is_finite()) {
            continue;
        }
        for w in order.windows(3) {
            distance[w[1]] += (column[w[2]] - column[w[0]]) / span;
        }
    }
    distance
}

/// Picks `keep` members of one front by removing, one at a time, the member with the smallest
/// crowding distance and updating its neighbours' distances (Kukkonen & Deb 2006, "Improved pruning
/// of non-dominated solutions based on crowding distance"). Spreads the survivors more evenly than
/// truncating by the one-shot crowding distance. Returns the kept positions, ascending.
/// Ties go to the higher position, so earlier members (the parents) are kept.
pub fn prune_by_crowding(front: &[&[f64]], keep: usize) -> Vec<usize> {
    use std::collections::BTreeSet;
    let n = front.len();
    if keep >= n {
        return (0..n).collect();
    }
    let n_obj = front.first().map_or(0, |p| p.len());
    const NONE: usize = usize::MAX;
    // Per objective: the members sorted, and each member's neighbours in that order.
    let mut prev = vec![vec![NONE; n]; n_obj];
    let mut next = vec![vec![NONE; n]; n_obj];
    let mut span = vec![0.0; n_obj];
    for obj in 0..n_obj {
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| front[a][obj].total_cmp(&front[b][obj]).then(a.cmp(&b)));
        for w in order.windows(2) {
            next[obj][w[0]] = w[1];
            prev[obj][w[1]] = w[0];
        }
        span[obj] = front[order[n - 1]][obj] - front[order[0]][obj];
    }
    let distance_of = |i: usize, prev: &[Vec<usize>], next: &[Vec<usize>]| -> f64 {
        let mut d = 0.0;
        for obj in 0..n_obj {
            let (p, q) = (prev[obj][i], next[obj][i]);
            if p == NONE || q == NONE {
                return f64::INFINITY;
            }
            if span[obj] > 0.0 && span[obj].is_finite() {
                d += (front[q][obj] - front[p][obj]) / span[obj];
            }
        }
        d
    };
    let mut distance: Vec<f64> = (0..n).map(|i| distance_of(i, &prev, &next)).collect();
    // Ordered by (distance, position descending): the first element is the next to go. Distances
    // are >= 0 (or infinite), whose bit patterns sort like the numbers.
    let key = |d: f64, i: usize| (d.to_bits(), usize::MAX - i);
    let mut queue: BTreeSet<(u64, usize)> = (0..n).map(|i| key(distance[i], i)).collect();
    let mut removed = vec![false; n];
    for _ in 0..(n - keep) {
        let (_, inv) = queue.pop_first().expect("members left");
        let i = usize::MAX - inv;
        removed[i] = true;
        let mut touched = Vec::with_capacity(2 * n_obj);
        for obj in 0..n_obj {
            let (p, q) = (prev[obj][i], next[obj][i]);
            if p != NONE {
                next[obj][p] = q;
                touched.push(p);
            }
            if q != NONE {
                prev[obj][q] = p;
                touched.push(q);
            }
        }
        for j in touched {
            if removed[j] {
                continue;
            }
            let d = distance_of(j, &prev, &next);
            if d != distance[j] {
                queue.remove(&key(distance[j], j));
                distance[j] = d;
                queue.insert(key(d, j));
            }
        }
    }
    (0..n).filter(|&i| !removed[i]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(v: &[[f64; 2]]) -> Vec<&[f64]> {
        v.iter().map(|r| r.as_slice()).collect()
    }

    /// Deb's O(M N^2) fast non-dominated sort, written out plainly, as the oracle.
    fn reference_ranks(points: &[&[f64]]) -> Vec<usize> {
        let n = points.len();
        let mut rank = vec![usize::MAX; n];
        let mut remaining: Vec<usize> = (0..n).collect();
        let mut k = 0;
        while !remaining.is_empty() {
            let front: Vec<usize> = remaining
                .iter()
                .copied()
                .filter(|&p| !remaining.iter().any(|&q| dominates(points[q], points[p])))
                .collect();
            for &p in &front {
                rank[p] = k;
            }
            remaining.retain(|p| !front.contains(p));
            k += 1;
        }
        rank
    }

    #[test]
    fn golden_ranks_and_crowding_distances() {
        // A fixed matrix worked by hand: three fronts, with a duplicate and ties.
        let f = [[1.0, 5.0], [2.0, 3.0], [3.0, 2.0], [5.0, 1.0], [2.0, 4.0], [4.0, 3.0], [2.0, 3.0], [6.0, 6.0]];
        let ranks = non_dominated_ranks(&rows(&f));
        assert_eq!(ranks, vec![0, 0, 0, 0, 1, 1, 0, 2]);
        let front0: Vec<&[f64]> = [0, 1, 2, 3, 6].iter().map(|&i| f[i].as_slice()).collect();
        let cd = crowding_distances(&front0);
        // by f1: (1,5) (2,3) (2,3)' (3,2) (5,1), by f2: (5,1) (3,2) (2,3) (2,3)' (1,5); spans 4 and 4.
        // (2,3): (2-1)/4 + (3-2)/4; (2,3)': (3-2)/4 + (5-3)/4; (3,2): (5-2)/4 + (3-1)/4.
        assert_eq!(cd, vec![f64::INFINITY, 0.5, 1.25, f64::INFINITY, 0.75]);
        let cd1 = crowding_distances(&[f[4].as_slice(), f[5].as_slice()]);
        assert_eq!(cd1, vec![f64::INFINITY; 2]);
    }

    #[test]
    fn constrained_ranks_put_feasible_first_then_smaller_violation() {
        let f = [[1.0, 1.0], [0.0, 0.0], [2.0, 2.0], [3.0, 0.5], [0.0, 0.0]];
        let cv = [0.0, 0.5, 0.0, 0.0, 0.2];
        let ranks = constrained_ranks(&rows(&f), &cv);
        assert_eq!(ranks, vec![0, 3, 1, 0, 2]);
        assert!(constrained_dominates(&f[2], 0.0, &f[1], 0.5));
        assert!(constrained_dominates(&f[1], 0.2, &f[4], 0.5));
        assert!(!constrained_dominates(&f[1], 0.5, &f[1], 0.5));
    }

    #[test]
    fn fast_paths_agree_with_the_plain_sort() {
        let mut s = 7u64;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s % 20) as f64
        };
        for n in [1, 2, 5, 50, 300] {
            let two: Vec<[f64; 2]> = (0..n).map(|_| [next(), next()]).collect();
            let p = rows(&two);
            assert_eq!(non_dominated_ranks(&p), reference_ranks(&p), "2-D, n = {n}");
            let three: Vec<[f64; 3]> = (0..n).map(|_| [next(), next(), next()]).collect();
            let p3: Vec<&[f64]> = three.iter().map(|r| r.as_slice()).collect();
            assert_eq!(non_dominated_ranks(&p3), reference_ranks(&p3), "3-D, n = {n}");
        }
    }
}
