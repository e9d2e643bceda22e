//! Uniform 2-D grid over the ground plane: the acceleration structure of a [`super::World`].
//!
//! Generated obstacles are mostly vertical (trunks, columns, walls) and the cave field is only
//! a few metres tall, so a grid of square cells in x-y, each listing every primitive whose
//! bounding box overlaps the cell's column, is both simple and effective. Storage is CSR
//! (`offsets` into one flat `items` array), built once.

use super::primitive::Aabb;
use glam::Vec3;

/// The grid. Cell `(ix, iy)` covers `[x0 + ix s, x0 + (ix+1) s) x [y0 + iy s, y0 + (iy+1) s)`.
#[derive(Clone, Debug)]
pub struct Grid {
    pub(crate) x0: f32,
    pub(crate) y0: f32,
    pub(crate) cell: f32,
    pub(crate) nx: i64,
    pub(crate) ny: i64,
    offsets: Vec<u32>,
    items: Vec<u32>,
}

impl Grid {
    /// Grid covering `extent` (x-y) with square cells of `cell` metres, listing each box of
    /// `boxes` (by index) in every cell its x-y footprint overlaps.
    pub fn build(extent: Aabb, cell: f32, boxes: &[Aabb]) -> Grid {
        let cell = cell.max(0.05);
        let x0 = extent.min.x;
        let y0 = extent.min.y;
        let nx = (((extent.max.x - x0) / cell).ceil() as i64).max(1);
        let ny = (((extent.max.y - y0) / cell).ceil() as i64).max(1);
        let mut g = Grid {
            x0,
            y0,
            cell,
            nx,
            ny,
            offsets: Vec::new(),
            items: Vec::new(),
        };
        let ncell = (nx * ny) as usize;
        let mut counts = vec![0u32; ncell + 1];
        let range = |g: &Grid, b: &Aabb| {
            let (ax, ay) = g.cell_of(b.min);
            let (bx, by) = g.cell_of(b.max);
            (
                ax.clamp(0, g.nx - 1),
                bx.clamp(0, g.nx - 1),
                ay.clamp(0, g.ny - 1),
                by.clamp(0, g.ny - 1),
            )
        };
        for b in boxes {
            let (ax, bx, ay, by) = range(&g, b);
            for iy in ay..=by {
                for ix in ax..=bx {
                    counts[(iy * nx + ix) as usize + 1] += 1;
                }
            }
        }
        for i in 0..ncell {
            counts[i + 1] += counts[i];
        }
        let mut fill = counts.clone();
        let mut items = vec![0u32; counts[ncell] as usize];
        for (k, b) in boxes.iter().enumerate() {
            let (ax, bx, ay, by) = range(&g, b);
            for iy in ay..=by {
                for ix in ax..=bx {
                    let c = (iy * nx + ix) as usize;
                    items[fill[c] as usize] = k as u32;
                    fill[c] += 1;
                }
            }
        }
        g.offsets = counts;
        g.items = items;
        g
    }

    /// Integer cell coordinates of `p` (may lie outside the grid).
    pub fn cell_of(&self, p: Vec3) -> (i64, i64) {
        (
            ((p.x - self.x0) / self.cell).floor() as i64,
            ((p.y - self.y0) / self.cell).floor() as i64,
        )
    }

    /// Primitive indices listed in cell `(ix, iy)`; empty outside the grid.
    pub fn cell_items(&self, ix: i64, iy: i64) -> &[u32] {
        if ix < 0 || iy < 0 || ix >= self.nx || iy >= self.ny {
            return &[];
        }
        let c = (iy * self.nx + ix) as usize;
        &self.items[self.offsets[c] as usize..self.offsets[c + 1] as usize]
    }

    /// Cells per axis `(nx, ny)`.
    pub fn dims(&self) -> (i64, i64) {
        (self.nx, self.ny)
    }

    /// Cell edge length (m).
    pub fn cell_size(&self) -> f32 {
        self.cell
    }

    /// Visit the primitives of the cells on the square ring at Chebyshev distance `k` around
    /// cell `(cx, cy)`.
    pub fn for_ring(&self, cx: i64, cy: i64, k: i64, mut f: impl FnMut(u32)) {
        let mut visit = |ix: i64, iy: i64| {
            for &i in self.cell_items(ix, iy) {
                f(i);
            }
        };
        if k == 0 {
            visit(cx, cy);
            return;
        }
        // Clip the ring to the grid to skip empty out-of-range cells quickly.
        let (y_lo, y_hi) = (cy - k, cy + k);
        let (x_lo, x_hi) = (cx - k, cx + k);
        for iy in [y_lo, y_hi] {
            if iy < 0 || iy >= self.ny {
                continue;
            }
            for ix in x_lo.max(0)..=x_hi.min(self.nx - 1) {
                visit(ix, iy);
            }
        }
        for ix in [x_lo, x_hi] {
            if ix < 0 || ix >= self.nx {
                continue;
            }
            for iy in (y_lo + 1).max(0)..=(y_hi - 1).min(self.ny - 1) {
                visit(ix, iy);
            }
        }
    }

    /// x-y distance from `p` to the outside of the block of cells within Chebyshev distance
    /// `k` of `p`'s cell: a lower bound on the distance to anything not listed in that block.
    pub fn ring_bound(&self, p: Vec3, cx: i64, cy: i64, k: i64) -> f32 {
        let bx0 = self.x0 + (cx - k) as f32 * self.cell;
        let bx1 = self.x0 + (cx + k + 1) as f32 * self.cell;
        let by0 = self.y0 + (cy - k) as f32 * self.cell;
        let by1 = self.y0 + (cy + k + 1) as f32 * self.cell;
        // The margin absorbs the rounding of `cell_of` near cell borders (stays conservative).
        ((p.x - bx0).min(bx1 - p.x).min(p.y - by0).min(by1 - p.y) - 1e-4).max(0.0)
    }

    /// Whether the block of radius `k` around `(cx, cy)` covers the whole grid.
    pub fn ring_covers_all(&self, cx: i64, cy: i64, k: i64) -> bool {
        cx - k <= 0 && cy - k <= 0 && cx + k >= self.nx - 1 && cy + k >= self.ny - 1
    }
}
