//! Fast marching on a 2-D node grid: first-order upwind eikonal solver, heap-based.
//!
//! Solves `|grad T(x)| = 1 / f(x)` for the arrival time `T` (here: a geodesic cost-to-go in
//! metres when `f = 1`) from a set of source nodes whose values are given. Nodes are spaced
//! `h` metres apart, row-major (`index = iy * nx + ix`). Sethian's method: the node with the
//! smallest tentative value is accepted (a binary heap with lazy deletion, ties broken by
//! node index so the result is deterministic), and each of its not yet accepted
//! 4-neighbours is updated from its accepted neighbours by the first-order upwind quadratic
//!
//! ```text
//! a = min(T[x-1], T[x+1]), b = min(T[y-1], T[y+1]) (accepted only), tau = h / f
//! T = a + tau                                  if b - a >= tau (one-sided)
//! T = (a + b + sqrt(2 tau^2 - (a - b)^2)) / 2  otherwise
//! ```
//!
//! A node with speed `f <= 0` is never entered (an obstacle). The error of the first-order
//! scheme on an empty grid is below a few percent of the distance (largest on the diagonals);
//! seeding the nodes around a point source with their exact distance removes the source
//! singularity (see the tests).

use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// A tentative value in the heap: ordered by value (smallest first), then node index.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Entry {
    t: f32,
    node: u32,
}

impl Eq for Entry {}

impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        // BinaryHeap is a max-heap: reverse both keys.
        other
            .t
            .total_cmp(&self.t)
            .then_with(|| other.node.cmp(&self.node))
    }
}

impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// Fast marching in place. On entry, finite entries of `value` are the sources (kept as
/// they are) and every other entry must be `+inf`; on return every node reachable from a
/// source through nodes of positive `speed` holds its arrival time, the rest stay `+inf`.
///
/// `speed` (1 / s per metre of cost, any positive scale) has `nx * ny` entries, `h` is the
/// node spacing (m).
///
/// # Panics
/// If `speed` or `value` does not have `nx * ny` entries or `nx * ny` exceeds `u32::MAX`.
pub fn march(nx: usize, ny: usize, h: f32, speed: &[f32], value: &mut [f32]) {
    let n = nx * ny;
    assert!(speed.len() == n && value.len() == n, "grid size mismatch");
    assert!(u32::try_from(n).is_ok(), "grid too large");
    let mut accepted: Vec<bool> = value.iter().map(|v| v.is_finite()).collect();
    let mut heap = BinaryHeap::new();
    for i in 0..n {
        if accepted[i] {
            continue;
        }
        if neighbours(i, nx, ny).any(|j| accepted[j]) && speed[i] > 0.0 {
            let t = update(i, nx, ny, h, speed[i], value, &accepted);
            value[i] = t;
            heap.push(Entry { t, node: i as u32 });
        }
    }
    while let Some(Entry { t, node }) = heap.pop() {
        let i = node as usize;
        if accepted[i] || t > value[i] {
            continue; // stale entry
        }
        accepted[i] = true;
        for j in neighbours(i, nx, ny) {
            if accepted[j] || speed[j] <= 0.0 {
                continue;
            }
            let tj = update(j, nx, ny, h, speed[j], value, &accepted);
            if tj < value[j] {
                value[j] = tj;
                heap.push(Entry {
                    t: tj,
                    node: j as u32,
                });
            }
        }
    }
    // Tentative values never accepted cannot exist: every pushed node is popped.
}

/// The 4-neighbours of node `i` inside the grid.
fn neighbours(i: usize, nx: usize, ny: usize) -> impl Iterator<Item = usize> {
    let (x, y) = (i % nx, i / nx);
    let left = (x > 0).then(|| i - 1);
    let right = (x + 1 < nx).then(|| i + 1);
    let down = (y > 0).then(|| i - nx);
    let up = (y + 1 < ny).then(|| i + nx);
    [left, right, down, up].into_iter().flatten()
}

/// First-order upwind update of node `i` from its accepted neighbours.
fn update(
    i: usize,
    nx: usize,
    ny: usize,
    h: f32,
    speed: f32,
    value: &[f32],
    accepted: &[bool],
) -> f32 {
    let (x, y) = (i % nx, i / nx);
    let pick = |j: usize| if accepted[j] { value[j] } else { f32::INFINITY };
    let mut a = f32::INFINITY;
    if x > 0 {
        a = a.min(pick(i - 1));
    }
    if x + 1 < nx {
        a = a.min(pick(i + 1));
    }
    let mut b = f32::INFINITY;
    if y > 0 {
        b = b.min(pick(i - nx));
    }
    if y + 1 < ny {
        b = b.min(pick(i + nx));
    }
    if a > b {
        std::mem::swap(&mut a, &mut b);
    }
    let tau = h / speed;
    if !b.is_finite() || b - a >= tau {
        a + tau
    } else {
        let d = a - b;
        0.5 * (a + b + (2.0 * tau * tau - d * d).sqrt())
    }
}

/// Bilinear interpolation of node values at grid coordinates `(gx, gy)` (in cells, node
/// `(0, 0)` at the origin) and its gradient with respect to `(gx, gy)` (per cell). `None`
/// outside `[0, nx - 1] x [0, ny - 1]` or where a corner is not finite.
pub fn bilinear(
    nx: usize,
    ny: usize,
    gx: f32,
    gy: f32,
    at: impl Fn(usize) -> f32,
) -> Option<(f32, [f32; 2])> {
    if !(gx >= 0.0 && gy >= 0.0 && gx <= (nx - 1) as f32 && gy <= (ny - 1) as f32) {
        return None;
    }
    let x0 = (gx.floor() as usize).min(nx.saturating_sub(2));
    let y0 = (gy.floor() as usize).min(ny.saturating_sub(2));
    let (x1, y1) = ((x0 + 1).min(nx - 1), (y0 + 1).min(ny - 1));
    let (fx, fy) = (gx - x0 as f32, gy - y0 as f32);
    let v00 = at(y0 * nx + x0);
    let v10 = at(y0 * nx + x1);
    let v01 = at(y1 * nx + x0);
    let v11 = at(y1 * nx + x1);
    if !(v00.is_finite() && v10.is_finite() && v01.is_finite() && v11.is_finite()) {
        return None;
    }
    let v0 = v00 + (v10 - v00) * fx;
    let v1 = v01 + (v11 - v01) * fx;
    let v = v0 + (v1 - v0) * fy;
    let dx = (v10 - v00) * (1.0 - fy) + (v11 - v01) * fy;
    let dy = v1 - v0;
    Some((v, [dx, dy]))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Source at grid point (sx, sy) (cells), nodes within 2 cells seeded exactly.
    fn point_source(nx: usize, ny: usize, h: f32, sx: f32, sy: f32) -> Vec<f32> {
        let mut v = vec![f32::INFINITY; nx * ny];
        for (i, slot) in v.iter_mut().enumerate() {
            let (x, y) = ((i % nx) as f32, (i / nx) as f32);
            let d = ((x - sx).powi(2) + (y - sy).powi(2)).sqrt();
            if d <= 2.0 {
                *slot = d * h;
            }
        }
        v
    }

    #[test]
    fn empty_grid_is_euclidean_within_grid_error() {
        let (nx, ny, h) = (81, 61, 0.2);
        let speed = vec![1.0; nx * ny];
        let (sx, sy) = (20.3, 30.6);
        let mut v = point_source(nx, ny, h, sx, sy);
        march(nx, ny, h, &speed, &mut v);
        let (mut worst, mut worst_far) = (0.0f32, 0.0f32);
        for (i, &t) in v.iter().enumerate() {
            let (x, y) = ((i % nx) as f32, (i / nx) as f32);
            let d = ((x - sx).powi(2) + (y - sy).powi(2)).sqrt() * h;
            assert!(t.is_finite());
            // First order: overestimates (most on the diagonals).
            assert!(t >= d - 1e-4, "{t} < {d}");
            worst = worst.max(t - d);
            if d > 2.0 {
                worst_far = worst_far.max((t - d) / d);
            }
        }
        eprintln!("worst {worst} m, {worst_far} relative beyond 2 m");
        assert!(
            worst < 0.6 && worst_far < 0.06,
            "error {worst} m, {worst_far} relative"
        );
        assert!(worst > 0.0, "suspiciously exact");
    }

    #[test]
    fn axis_distances_are_exact() {
        let (nx, ny, h) = (50, 5, 0.25);
        let speed = vec![2.0; nx * ny];
        let mut v = vec![f32::INFINITY; nx * ny];
        for y in 0..ny {
            v[y * nx] = 0.0; // a line source along x = 0
        }
        march(nx, ny, h, &speed, &mut v);
        for y in 0..ny {
            for x in 0..nx {
                let want = x as f32 * h / 2.0;
                assert!((v[y * nx + x] - want).abs() < 1e-4);
            }
        }
    }

    #[test]
    fn geodesic_goes_around_a_wall() {
        // Wall at x = 30 from y = 0 to y = 45 (cells): the way from the left half to the
        // source on the right goes round its free end at the top.
        let (nx, ny, h) = (61, 61, 0.2);
        let mut speed = vec![1.0; nx * ny];
        for y in 0..=45 {
            speed[y * nx + 30] = 0.0;
        }
        let mut v = point_source(nx, ny, h, 45.0, 20.0);
        march(nx, ny, h, &speed, &mut v);
        let i = 20 * nx + 15; // behind the wall, same row as the source
        let euclid = 30.0 * h;
        // Around the wall end (30, 46): |(15,20)-(30,46)| + |(30,46)-(45,20)| cells.
        let around = 2.0 * (15.0f32.powi(2) + 26.0f32.powi(2)).sqrt() * h;
        assert!(v[i] > euclid * 1.5, "{} vs euclid {euclid}", v[i]);
        assert!(
            (v[i] - around).abs() < 0.06 * around,
            "{} vs {around}",
            v[i]
        );
        // Descending the gradient from there heads up towards the wall's end, not right
        // into the wall.
        let (_, g) = bilinear(nx, ny, 15.5, 20.5, |j| v[j]).unwrap();
        let descent = [-g[0], -g[1]];
        assert!(
            descent[1] > 0.0 && descent[1] > descent[0].abs(),
            "{descent:?}"
        );
        // Wall nodes are never entered.
        assert!(v[10 * nx + 30].is_infinite());
    }

    #[test]
    fn bilinear_interpolates_and_differentiates() {
        // A plane is reproduced exactly with its gradient.
        let (nx, ny) = (4, 3);
        let f = |j: usize| 2.0 * (j % nx) as f32 - 0.5 * (j / nx) as f32 + 1.0;
        let (v, g) = bilinear(nx, ny, 1.25, 0.5, f).unwrap();
        assert!((v - (2.5 - 0.25 + 1.0)).abs() < 1e-6);
        assert!((g[0] - 2.0).abs() < 1e-6 && (g[1] + 0.5).abs() < 1e-6);
        // The last node is inside; beyond it is not.
        assert!(bilinear(nx, ny, 3.0, 2.0, f).is_some());
        assert!(bilinear(nx, ny, 3.01, 1.0, f).is_none());
        assert!(bilinear(nx, ny, -0.01, 1.0, f).is_none());
        assert!(bilinear(nx, ny, f32::NAN, 1.0, f).is_none());
        assert!(bilinear(nx, ny, 1.0, 1.0, |_| f32::INFINITY).is_none());
    }
}
