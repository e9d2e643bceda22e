//! Arena planning: where each activation tensor lives in the caller's arena.
//!
//! Each arena tensor has a lifetime `[first, last]` in op steps: it is written by op `first`
//! and last read by op `last` (the head output lives to the end, it is dequantized after the
//! last op; the observation map is written before op 0). Two tensors may share bytes when
//! their lifetimes do not overlap. An op's output and its inputs are live at the same step, so
//! they never alias: no kernel runs in place.
//!
//! The offsets come from the greedy-by-size heuristic of TFLite Micro's memory planner:
//! tensors are placed largest first (ties: lower id first), each at the lowest offset,
//! aligned to [`ALIGN`], that does not intersect an already placed tensor with an overlapping
//! lifetime. The arena requirement is the highest end offset, typically close to the largest
//! pair of simultaneously live tensors, not their sum. Deterministic: the same graph gives the
//! same plan on every target.

/// Alignment of every tensor offset in the arena, bytes.
pub const ALIGN: usize = 4;

/// Largest arena a plan may need, bytes (16 MiB). Sixteen times the SRAM of the target, so no
/// real model is near it; far below `u32::MAX`, so offsets, ends and the
/// [`crate::planner::DEPTH_BYTES`] added on top never overflow a 32-bit `usize`.
pub const MAX_ARENA_BYTES: usize = 16 << 20;

/// Size and lifetime of one tensor to place. `size == 0` marks a tensor that does not live in
/// the arena (the caller's depth input); it gets offset 0 and constrains nothing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Lifetime {
    /// Bytes.
    pub size: usize,
    /// First step at which it is live (written).
    pub first: u16,
    /// Last step at which it is live (read).
    pub last: u16,
}

impl Lifetime {
    fn overlaps(&self, other: &Lifetime) -> bool {
        self.first <= other.last && other.first <= self.last
    }
}

/// Planning failures.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ArenaError {
    /// `offsets` is shorter than `lifetimes` or `order` too short.
    Capacity,
    /// The plan would exceed `usize` (or `u32`) bytes.
    Overflow,
    /// The plan needs more than [`MAX_ARENA_BYTES`].
    TooLarge,
}

impl core::fmt::Display for ArenaError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ArenaError::Capacity => f.write_str(
                "arena planning scratch too short: fewer offset or order entries than tensors \
                 (or more than 65535 tensors)",
            ),
            ArenaError::Overflow => {
                f.write_str("arena plan overflows: its size does not fit in usize or u32")
            }
            ArenaError::TooLarge => write!(
                f,
                "arena plan needs more than {MAX_ARENA_BYTES} bytes ({} MiB)",
                MAX_ARENA_BYTES >> 20
            ),
        }
    }
}

impl core::error::Error for ArenaError {}

fn align_up(n: usize) -> Option<usize> {
    n.checked_add(ALIGN - 1).map(|v| v / ALIGN * ALIGN)
}

/// Places the tensors; writes one offset per lifetime into `offsets` and returns the arena
/// bytes needed. `order` is scratch space of at least `lifetimes.len()` entries.
pub fn plan(
    lifetimes: &[Lifetime],
    offsets: &mut [usize],
    order: &mut [u16],
) -> Result<usize, ArenaError> {
    let n = lifetimes.len();
    let offsets = offsets.get_mut(..n).ok_or(ArenaError::Capacity)?;
    let order = order.get_mut(..n).ok_or(ArenaError::Capacity)?;
    if n > u16::MAX as usize {
        return Err(ArenaError::Capacity);
    }
    for (i, o) in order.iter_mut().enumerate() {
        *o = i as u16;
    }
    let size_of = |i: u16| lifetimes.get(i as usize).map_or(0, |l| l.size);
    // Largest first; stable tie-break on the id keeps the plan deterministic.
    order.sort_unstable_by(|&a, &b| size_of(b).cmp(&size_of(a)).then(a.cmp(&b)));
    offsets.fill(0);
    let mut total = 0usize;
    for (rank, &id) in order.iter().enumerate() {
        let Some(me) = lifetimes.get(id as usize).copied() else {
            return Err(ArenaError::Capacity);
        };
        if me.size == 0 {
            continue;
        }
        let size = align_up(me.size).ok_or(ArenaError::Overflow)?;
        // Candidates: 0 and the end of each conflicting placed tensor; take the lowest that
        // fits among all conflicting placed tensors.
        let placed = order.get(..rank).unwrap_or(&[]);
        let conflicts = |offset: usize| {
            placed.iter().any(|&p| {
                let (Some(other), Some(&o)) = (lifetimes.get(p as usize), offsets.get(p as usize))
                else {
                    return false;
                };
                other.size != 0
                    && me.overlaps(other)
                    && offset < o.saturating_add(other.size)
                    && o < offset.saturating_add(size)
            })
        };
        let mut best: Option<usize> = None;
        let candidates = core::iter::once(0usize).chain(placed.iter().filter_map(|&p| {
            let other = lifetimes.get(p as usize)?;
            let o = *offsets.get(p as usize)?;
            if other.size != 0 && me.overlaps(other) {
                align_up(o.checked_add(other.size)?)
            } else {
                None
            }
        }));
        for c in candidates {
            if best.is_none_or(|b| c < b) && !conflicts(c) {
                best = Some(c);
            }
        }
        let offset = best.ok_or(ArenaError::Overflow)?;
        if let Some(slot) = offsets.get_mut(id as usize) {
            *slot = offset;
        }
        let end = offset.checked_add(size).ok_or(ArenaError::Overflow)?;
        if end > MAX_ARENA_BYTES {
            return Err(ArenaError::TooLarge);
        }
        total = total.max(end);
    }
    Ok(total)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_disjoint(l: &[Lifetime], off: &[usize]) {
        for i in 0..l.len() {
            for j in 0..i {
                if l[i].size == 0 || l[j].size == 0 || !l[i].overlaps(&l[j]) {
                    continue;
                }
                let (a, b) = (off[i], off[j]);
                assert!(a + l[i].size <= b || b + l[j].size <= a, "{i} {j} alias");
            }
        }
    }

    #[test]
    fn arena_is_capped() {
        // Two live 9 MiB tensors need 18 MiB: beyond the cap (accepted up to 4 GiB before).
        let big = Lifetime {
            size: 9 << 20,
            first: 0,
            last: 1,
        };
        let mut off = [0; 2];
        let mut order = [0; 2];
        assert_eq!(
            plan(&[big, big], &mut off, &mut order),
            Err(ArenaError::TooLarge)
        );
        let huge = Lifetime {
            size: usize::MAX,
            ..big
        };
        assert!(plan(&[huge], &mut off, &mut order).is_err());
        let fits = Lifetime {
            size: MAX_ARENA_BYTES / 2,
            ..big
        };
        assert_eq!(
            plan(&[fits, fits], &mut off, &mut order),
            Ok(MAX_ARENA_BYTES)
        );
    }

    #[test]
    fn chain_reuses_memory_ping_pong() {
        // A chain t0 -> t1 -> t2 -> t3 -> t4: only neighbours are live together.
        let sizes = [1000, 800, 600, 400, 200];
        let l: [Lifetime; 5] = core::array::from_fn(|i| Lifetime {
            size: sizes[i],
            first: i as u16,
            last: i as u16 + 1,
        });
        let mut off = [0; 5];
        let mut order = [0; 5];
        let need = plan(&l, &mut off, &mut order).unwrap();
        check_disjoint(&l, &off);
        assert_eq!(need, 1800, "largest live pair, not the sum 3000");
    }

    #[test]
    fn residual_keeps_skip_alive() {
        // x (step 0..2) feeds conv a (1..2) and the add at step 2; output at 2..3.
        let l = [
            Lifetime {
                size: 100,
                first: 0,
                last: 2,
            },
            Lifetime {
                size: 100,
                first: 1,
                last: 2,
            },
            Lifetime {
                size: 100,
                first: 2,
                last: 3,
            },
            Lifetime {
                size: 100,
                first: 3,
                last: 4,
            },
            Lifetime {
                size: 0,
                first: 0,
                last: 4,
            },
        ];
        let mut off = [0; 5];
        let mut order = [0; 5];
        let need = plan(&l, &mut off, &mut order).unwrap();
        check_disjoint(&l, &off);
        assert_eq!(need, 300);
    }

    #[test]
    fn random_lifetimes_never_alias() {
        let mut rng = fastrand::Rng::with_seed(42);
        for _ in 0..200 {
            let n = rng.usize(1..40);
            let l: [Lifetime; 40] = core::array::from_fn(|_| {
                let first = rng.u16(0..30);
                Lifetime {
                    size: rng.usize(0..5000),
                    first,
                    last: first + rng.u16(0..6),
                }
            });
            let mut off = [0; 40];
            let mut order = [0; 40];
            let need = plan(&l[..n], &mut off, &mut order).unwrap();
            check_disjoint(&l[..n], &off[..n]);
            let sum: usize = l[..n].iter().map(|t| align_up(t.size).unwrap()).sum();
            assert!(need <= sum);
            for i in 0..n {
                if l[i].size > 0 {
                    assert!(off[i] + l[i].size <= need);
                    assert_eq!(off[i] % ALIGN, 0);
                }
            }
        }
    }
}
