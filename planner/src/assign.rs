//! Which robot goes to which start point: the assignment that minimises the longest walk
//! (bottleneck assignment), by bisection over the candidate distances with a bipartite matching
//! (Kuhn's augmenting paths) at each threshold. N ≤ 32, so O(N⁴ log N) is nothing.

use nalgebra::Vector2;

/// `robots[i]` → index of its start point in `starts`, and the longest walk (m).
pub fn bottleneck(robots: &[Vector2<f64>], starts: &[Vector2<f64>]) -> (Vec<usize>, f64) {
    let n = robots.len();
    assert_eq!(n, starts.len(), "one start point per robot");
    let d: Vec<Vec<f64>> = robots
        .iter()
        .map(|r| starts.iter().map(|s| (r - s).norm()).collect())
        .collect();
    let mut candidates: Vec<f64> = d.iter().flatten().copied().collect();
    candidates.sort_by(f64::total_cmp);
    candidates.dedup();
    let (mut lo, mut hi) = (0, candidates.len() - 1);
    let mut best =
        matching(&d, candidates[hi]).expect("a complete matching exists at the largest distance");
    while lo < hi {
        let mid = (lo + hi) / 2;
        match matching(&d, candidates[mid]) {
            Some(m) => {
                best = m;
                hi = mid;
            }
            None => lo = mid + 1,
        }
    }
    let longest = (0..n).map(|i| d[i][best[i]]).fold(0.0, f64::max);
    (best, longest)
}

/// A perfect matching using only pairs within `limit`, if one exists.
fn matching(d: &[Vec<f64>], limit: f64) -> Option<Vec<usize>> {
    let n = d.len();
    let mut owner: Vec<Option<usize>> = vec![None; n];
    fn augment(
        i: usize,
        d: &[Vec<f64>],
        limit: f64,
        seen: &mut [bool],
        owner: &mut [Option<usize>],
    ) -> bool {
        for k in 0..d.len() {
            if d[i][k] <= limit && !seen[k] {
                seen[k] = true;
                if owner[k].is_none_or(|j| augment(j, d, limit, seen, owner)) {
                    owner[k] = Some(i);
                    return true;
                }
            }
        }
        false
    }
    for i in 0..n {
        let mut seen = vec![false; n];
        if !augment(i, d, limit, &mut seen, &mut owner) {
            return None;
        }
    }
    let mut of_robot = vec![0; n];
    for (k, o) in owner.iter().enumerate() {
        of_robot[o.expect("perfect matching")] = k;
    }
    Some(of_robot)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimises_the_longest_walk() {
        let v = |x: f64, y: f64| Vector2::new(x, y);
        // Greedy nearest-first would send robot 0 to start 0 (1 m) and leave robot 1 a 3 m walk.
        let robots = [v(1.0, 0.0), v(2.0, 0.0)];
        let starts = [v(0.0, 0.0), v(3.0, 0.0)];
        let (a, longest) = bottleneck(&robots, &starts);
        assert_eq!(a, vec![0, 1]);
        assert!((longest - 1.0).abs() < 1e-12);
        // Brute force over all 4! assignments agrees.
        let robots = [v(0.1, 0.9), v(0.8, 0.2), v(0.5, 0.5), v(0.0, 0.0)];
        let starts = [v(1.0, 1.0), v(0.0, 1.0), v(1.0, 0.0), v(0.3, 0.3)];
        let (_, longest) = bottleneck(&robots, &starts);
        let mut best = f64::INFINITY;
        let mut perm = [0, 1, 2, 3];
        fn permute(k: usize, p: &mut [usize; 4], f: &mut dyn FnMut(&[usize; 4])) {
            if k == 4 {
                f(p);
                return;
            }
            for i in k..4 {
                p.swap(k, i);
                permute(k + 1, p, f);
                p.swap(k, i);
            }
        }
        permute(0, &mut perm, &mut |p| {
            best = best.min(
                (0..4)
                    .map(|i| (robots[i] - starts[p[i]]).norm())
                    .fold(0.0, f64::max),
            );
        });
        assert!((longest - best).abs() < 1e-12);
    }
}
