//! Uniform cell grid for neighbour search, rebuilt by counting sort.
//!
//! With cells of the search radius `h` (the seed's grid), every neighbour of a
//! particle lies in the 3×3 cells around it. Cells may also be `h/2`, searched
//! 5×5: the searched area drops from 9h² to 6.25h², 30% fewer candidates.
//! After [`CellGrid::sort`] the particle arrays are reordered by cell
//! (row-major), which makes the cells of one row a single contiguous index
//! range: a neighbour query is 3 (or 5) slices, no lists, no allocation, and
//! memory access is cache-friendly.

use glam::Vec2;
use rayon::prelude::*;
use std::ops::Range;

/// Particles per rayon task in the sort and the gathers.
const MIN_CHUNK: usize = 1024;

/// Largest number of cells per search radius.
pub const MAX_REACH: usize = 2;

/// A uniform grid over an axis-aligned box; positions outside are clamped to
/// the border cells (they still find all neighbours, just less efficiently).
#[derive(Debug, Clone)]
pub struct CellGrid {
    /// Cells of the grid as built, along x and y: the largest extent a fitted
    /// sort may use.
    frame: (usize, usize),
    /// First cell (x, y) of the fitted grid in the grid as built.
    offset: (usize, usize),
    /// After [`CellGrid::fit_and_sort`]: the box of the sorted positions grown
    /// by the radius, outside which nothing has a neighbour.
    near: Option<(Vec2, Vec2)>,
    origin: Vec2,
    radius: f32,
    reach: usize,
    cell: f32,
    inv_cell: f32,
    nx: usize,
    ny: usize,
    /// `cell_start[c]..cell_start[c + 1]` are the sorted indices in cell `c`.
    cell_start: Vec<u32>,
    /// Scratch: cell index of each particle (unsorted order).
    cell_of: Vec<u32>,
}

impl CellGrid {
    /// A grid covering `min..max` for searches of radius `cell`, with square
    /// cells of side `cell` (3×3 search).
    pub fn new(min: Vec2, max: Vec2, cell: f32) -> Self {
        Self::subdivided(min, max, cell, 1)
    }

    /// A grid for searches of radius `radius` with cells of side `radius / sub`
    /// (`sub` = 1 or 2; a (2·sub + 1)² block of cells is searched).
    pub fn subdivided(min: Vec2, max: Vec2, radius: f32, sub: usize) -> Self {
        let reach = sub.clamp(1, MAX_REACH);
        let cell = radius / reach as f32;
        let size = (max - min).max(Vec2::splat(cell));
        let nx = ((size.x / cell).ceil() as usize).max(1);
        let ny = ((size.y / cell).ceil() as usize).max(1);
        CellGrid {
            frame: (nx, ny),
            offset: (0, 0),
            near: None,
            origin: min,
            radius,
            reach,
            cell,
            inv_cell: 1.0 / cell,
            nx,
            ny,
            cell_start: vec![0; nx * ny + 1],
            cell_of: Vec::new(),
        }
    }

    /// [`CellGrid::sort`] on the cells of the grid as built that hold
    /// `positions`, not all of them: a dam-break column fills a seventh of its
    /// tank, and the sort's work over the cells shrinks with it. The cells stay
    /// those of the full grid (see [`CellGrid::coords`]), so a particle's cell,
    /// and the sorted order, do not depend on the fit. Queries from outside still find all their neighbours
    /// (clamped to the border cells), and those farther than the radius from
    /// every position get empty ranges at once (wall particles far from the fluid).
    pub fn fit_and_sort(&mut self, positions: &[Vec2], order: &mut Vec<u32>) {
        let (nx0, ny0) = self.frame;
        let (lo, hi) = positions
            .par_iter()
            .with_min_len(4 * MIN_CHUNK)
            .fold(
                || (Vec2::INFINITY, Vec2::NEG_INFINITY),
                |(lo, hi), &p| (lo.min(p), hi.max(p)),
            )
            .reduce(
                || (Vec2::INFINITY, Vec2::NEG_INFINITY),
                |a, b| (a.0.min(b.0), a.1.max(b.1)),
            );
        // `as usize` saturates: below the frame (and NaN, and no positions) is 0.
        let o = self.origin;
        let cell = |v: f32, n: usize| ((v * self.inv_cell) as usize).min(n - 1);
        let (x0, y0) = (cell(lo.x - o.x, nx0), cell(lo.y - o.y, ny0));
        let (x1, y1) = (cell(hi.x - o.x, nx0).max(x0), cell(hi.y - o.y, ny0).max(y0));
        self.offset = (x0, y0);
        self.nx = x1 - x0 + 1;
        self.ny = y1 - y0 + 1;
        self.sort_cells(positions, order);
        // Grown a little more than the radius: the box must not round inwards
        // past a pair that the distance test (r² < h²) accepts.
        let grow = Vec2::splat(self.radius * (1.0 + 1e-5)) + 1e-5 * (hi - lo).abs();
        self.near = Some((lo - grow, hi + grow));
    }

    /// Cells along x and y.
    pub fn dims(&self) -> (usize, usize) {
        (self.nx, self.ny)
    }

    /// Cell side (m).
    pub fn cell_size(&self) -> f32 {
        self.cell
    }

    /// Cell coordinates of a position, clamped into the grid: the cell of the
    /// grid as built less the fitted grid's offset, so that both give a particle
    /// the same cell to the bit.
    #[inline(always)]
    pub fn coords(&self, p: Vec2) -> (usize, usize) {
        let q = (p - self.origin) * self.inv_cell;
        // `as usize` saturates negatives and NaN to 0.
        let cx = (q.x as usize)
            .saturating_sub(self.offset.0)
            .min(self.nx - 1);
        let cy = (q.y as usize)
            .saturating_sub(self.offset.1)
            .min(self.ny - 1);
        (cx, cy)
    }

    /// Counting sort of `positions` by cell. Writes into `order` the stable
    /// permutation such that `order[k]` is the old index of the particle that
    /// goes to sorted slot `k`; the caller gathers its arrays with it.
    pub fn sort(&mut self, positions: &[Vec2], order: &mut Vec<u32>) {
        let (nx, ny) = self.frame;
        (self.offset, self.nx, self.ny, self.near) = ((0, 0), nx, ny, None);
        self.sort_cells(positions, order);
    }

    /// The counting sort on the grid's current cells.
    fn sort_cells(&mut self, positions: &[Vec2], order: &mut Vec<u32>) {
        let ncell = self.nx * self.ny;
        self.cell_start.clear();
        self.cell_start.resize(ncell + 1, 0);
        // The cell of each particle (in parallel for many particles: the
        // float work), and the counts.
        let mut cell_of = std::mem::take(&mut self.cell_of);
        let mut counts = std::mem::take(&mut self.cell_start);
        cell_of.clear();
        let cell = |p: Vec2| {
            let (cx, cy) = self.coords(p);
            (cy * self.nx + cx) as u32
        };
        if positions.len() < PARALLEL_FROM {
            // One loop: in parallel, at 10k particles, the cells took 26 µs
            // on two threads and the counts 8 after them.
            cell_of.extend(positions.iter().map(|&p| {
                let c = cell(p);
                counts[c as usize + 1] += 1;
                c
            }));
        } else {
            cell_of.par_extend(
                positions
                    .par_iter()
                    .with_min_len(MIN_CHUNK)
                    .map(|&p| cell(p)),
            );
            for &c in &cell_of {
                counts[c as usize + 1] += 1;
            }
        }
        self.cell_of = cell_of;
        self.cell_start = counts;
        // The count of cell c sits at c + 1; replace it by the start of cell
        // c (exclusive prefix sum, the running total in a register: summing in
        // place chained every cell through a store and a reload, 1.3 ms of a
        // 19 ms step at 100k particles and 483k cells).
        let mut total = 0u32;
        for slot in &mut self.cell_start[1..] {
            let count = *slot;
            *slot = total;
            total += count;
        }
        order.clear();
        order.resize(positions.len(), 0);
        // Scatter, cell_start[c + 1] as the cursor of cell c: stable and
        // deterministic, and it ends at the start of cell c + 1, as it must.
        for (i, &c) in self.cell_of.iter().enumerate() {
            let slot = &mut self.cell_start[c as usize + 1];
            order[*slot as usize] = i as u32;
            *slot += 1;
        }
    }

    /// The first sorted index of each cell of the fitted grid, row by row
    /// (`dims().0` cells a row), and one past the last: cell `c` holds
    /// `starts[c]..starts[c + 1]`. Valid after a sort.
    pub fn cell_starts(&self) -> &[u32] {
        &self.cell_start
    }

    /// Sorted index range of the cells `cx0..=cx1` of row `cy`.
    #[inline(always)]
    pub fn row_range(&self, cy: usize, cx0: usize, cx1: usize) -> Range<usize> {
        let a = self.cell_start[cy * self.nx + cx0] as usize;
        let b = self.cell_start[cy * self.nx + cx1 + 1] as usize;
        a..b
    }

    /// The contiguous sorted index ranges (one per cell row, unused ones empty)
    /// that hold every particle within the search radius of `p`. Valid after
    /// [`CellGrid::sort`].
    #[inline(always)]
    pub fn neighbour_ranges(&self, p: Vec2) -> [Range<usize>; 2 * MAX_REACH + 1] {
        if let Some((lo, hi)) = self.near
            && !(p.cmpge(lo).all() && p.cmple(hi).all())
        {
            return std::array::from_fn(|_| 0..0);
        }
        let (cx, cy) = self.coords(p);
        let r = self.reach;
        let cx0 = cx.saturating_sub(r);
        let cx1 = (cx + r).min(self.nx - 1);
        let y0 = cy.saturating_sub(r);
        let y1 = (cy + r).min(self.ny - 1);
        // Filled in place: through `std::array::from_fn` the ranges were built
        // out of line (1.8% of a DFSPH step on one thread, in its list build).
        let mut out: [Range<usize>; 2 * MAX_REACH + 1] = Default::default();
        for (k, o) in out.iter_mut().enumerate() {
            let y = y0 + k;
            if y <= y1 {
                *o = self.row_range(y, cx0, cx1);
            }
        }
        out
    }

    /// The index ranges of the *forward half* of the neighbourhood of sorted
    /// particle `i` at `p`: its own row after `i`, and the `reach` rows above.
    /// Every unordered neighbour pair {i, j} is found exactly once, from the
    /// smaller index, which lets pair terms be computed once and applied to both
    /// (Newton's third law).
    #[inline(always)]
    pub fn forward_ranges(&self, p: Vec2, i: usize) -> [Range<usize>; MAX_REACH + 1] {
        let (cx, cy) = self.coords(p);
        let r = self.reach;
        let cx0 = cx.saturating_sub(r);
        let cx1 = (cx + r).min(self.nx - 1);
        // A loop into a default array, not `std::array::from_fn`: that one was
        // compiled out of line, 5% of a WCSPH step at 100k particles.
        let mut out: [Range<usize>; MAX_REACH + 1] = Default::default();
        let own = self.row_range(cy, cx0, cx1);
        out[0] = (i + 1).max(own.start)..own.end;
        for (k, slot) in out.iter_mut().enumerate().take(r + 1).skip(1) {
            if cy + k < self.ny {
                *slot = self.row_range(cy + k, cx0, cx1);
            }
        }
        out
    }

    /// Bands of `rows` cell rows (at least twice the reach), bottom to top, with
    /// the sorted particles each owns, the index range its forward pair terms can
    /// touch (its own rows and `reach` rows above), and the range its particles'
    /// whole neighbourhoods lie in (`reach` rows below and above too). Bands of
    /// the same parity then have disjoint neighbourhood ranges (hence disjoint
    /// write ranges), so they can run in parallel.
    pub fn bands(&self, rows: usize) -> Vec<Band> {
        let mut out = Vec::new();
        self.bands_into(rows, &mut out);
        out
    }

    /// [`CellGrid::bands`] into a reused buffer (no allocation once it is large enough).
    pub fn bands_into(&self, rows: usize, out: &mut Vec<Band>) {
        let rows = rows.max(2 * self.reach);
        let start = |y: usize| self.cell_start[y.min(self.ny) * self.nx] as usize;
        out.clear();
        out.extend((0..self.ny).step_by(rows).map(|y0| {
            let y1 = (y0 + rows).min(self.ny);
            Band {
                own: start(y0)..start(y1),
                write: start(y0)..start(y1 + self.reach),
                around: start(y0.saturating_sub(self.reach))..start(y1 + self.reach),
            }
        }));
    }

    /// Search radius (m).
    pub fn radius(&self) -> f32 {
        self.radius
    }

    /// Calls `f(j, r²)` for every sorted particle `j` with |p − xⱼ|² < h²,
    /// `h` the search radius; `sorted` are the positions in sorted order.
    #[inline(always)]
    pub fn for_each_neighbour(&self, p: Vec2, sorted: &[Vec2], mut f: impl FnMut(usize, f32)) {
        let h2 = self.radius * self.radius;
        for range in self.neighbour_ranges(p) {
            for j in range {
                let r2 = (p - sorted[j]).length_squared();
                if r2 < h2 {
                    f(j, r2);
                }
            }
        }
    }
}

/// A band of cell rows, see [`CellGrid::bands`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Band {
    /// Sorted indices of the particles in the band.
    pub own: Range<usize>,
    /// Sorted indices that forward pair terms of these particles can reach.
    pub write: Range<usize>,
    /// Sorted indices of every particle within reach of these particles.
    pub around: Range<usize>,
}

/// Periodic images in x: copies, shifted by ∓width, of the particles within the
/// search radius of the left or right edge of a domain periodic in x, in their
/// own cell grid (the same geometry as the particles' grid, which spans one
/// radius beyond each edge).
///
/// Why images and not a wrapped stencil: the symmetric pair passes and their
/// row bands stay exactly as they are (no per-pair offset, no branch in the
/// non-periodic loops). A particle near the seam gathers the images near it
/// one-sidedly, as it gathers wall particles; its partner across the seam does
/// the same with the image of the first, so each pair across the seam acts once
/// on each of its two particles. That is the minimum-image pair set as long as
/// width ≥ 2 radii (a pair then has at most one image in range).
#[derive(Debug, Clone)]
pub struct PeriodicImages {
    width: f32,
    radius: f32,
    /// Cell grid of the images.
    pub grid: CellGrid,
    /// Image positions, sorted by cell of `grid`.
    pub x: Vec<Vec2>,
    /// Index of each (sorted) image's source particle.
    pub source: Vec<u32>,
    unsorted: Vec<Vec2>,
    unsorted_source: Vec<u32>,
    order: Vec<u32>,
}

impl PeriodicImages {
    /// Images for a domain of `width` periodic in x, searched within `radius`
    /// through `grid` (a copy of the particles' grid: same cells).
    pub fn new(width: f32, radius: f32, grid: CellGrid) -> Self {
        PeriodicImages {
            width,
            radius,
            grid,
            x: Vec::new(),
            source: Vec::new(),
            unsorted: Vec::new(),
            unsorted_source: Vec::new(),
            order: Vec::new(),
        }
    }

    /// Rebuilds the images of `positions` (all with 0 ≤ x < width).
    pub fn build(&mut self, positions: &[Vec2]) {
        let (l, h) = (self.width, self.radius);
        self.unsorted.clear();
        self.unsorted_source.clear();
        for (i, &p) in positions.iter().enumerate() {
            if p.x < h {
                self.unsorted.push(p + Vec2::new(l, 0.0));
                self.unsorted_source.push(i as u32);
            }
            if p.x >= l - h {
                self.unsorted.push(p - Vec2::new(l, 0.0));
                self.unsorted_source.push(i as u32);
            }
        }
        self.grid.sort(&self.unsorted, &mut self.order);
        gather(&self.unsorted, &self.order, &mut self.x);
        gather(&self.unsorted_source, &self.order, &mut self.source);
    }

    /// The image index ranges to search around `p`: `None` unless `p` lies
    /// within the search radius of the seam. (`None` rather than five empty
    /// ranges, as for the walls, `sph::Boundary::ranges_near`, where copying
    /// them for every particle was measured.)
    #[inline(always)]
    pub fn ranges_near(&self, p: Vec2) -> Option<[Range<usize>; 2 * MAX_REACH + 1]> {
        (p.x < self.radius || p.x > self.width - self.radius).then(|| self.grid.neighbour_ranges(p))
    }

    /// Brings x back into [0, width).
    #[inline(always)]
    pub fn wrap(&self, p: Vec2) -> Vec2 {
        wrap_x(p, self.width)
    }
}

/// `p` with x brought back into [0, `width`).
#[inline(always)]
pub fn wrap_x(p: Vec2, width: f32) -> Vec2 {
    let x = p.x - width * (p.x / width).floor();
    // Rounding can land a tiny negative x exactly on `width`.
    Vec2::new(if x >= width { 0.0 } else { x }, p.y)
}

/// Gathers `src` through `order` into `dst` (`dst[k] = src[order[k]]`), in
/// parallel chunks from [`PARALLEL_FROM`] elements on; below, serially (at
/// 10k particles a parallel gather took longer on two threads than on one).
pub fn gather<T: Copy + Default + Send + Sync>(src: &[T], order: &[u32], dst: &mut Vec<T>) {
    let copy = |d: &mut [T], o: &[u32]| {
        for (d, &i) in d.iter_mut().zip(o) {
            *d = src[i as usize];
        }
    };
    dst.resize(order.len(), T::default());
    if order.len() < PARALLEL_FROM {
        copy(dst, order);
    } else {
        dst.par_chunks_mut(MIN_CHUNK)
            .zip(order.par_chunks(MIN_CHUNK))
            .for_each(|(d, o)| copy(d, o));
    }
}

/// Particles from which the counting sort finds their cells, and [`gather`]
/// copies, in parallel: below, the tasks cost more than they save.
const PARALLEL_FROM: usize = 1 << 15;

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute(points: &[Vec2], p: Vec2, h: f32) -> Vec<usize> {
        let mut v: Vec<usize> = (0..points.len())
            .filter(|&j| (p - points[j]).length_squared() < h * h)
            .collect();
        v.sort();
        v
    }

    fn grid_neighbours(
        points: &[Vec2],
        min: Vec2,
        max: Vec2,
        h: f32,
        sub: usize,
    ) -> Vec<Vec<usize>> {
        let mut g = CellGrid::subdivided(min, max, h, sub);
        let mut order = Vec::new();
        g.sort(points, &mut order);
        let mut sorted = Vec::new();
        gather(points, &order, &mut sorted);
        points
            .iter()
            .map(|&p| {
                let mut v = Vec::new();
                g.for_each_neighbour(p, &sorted, |j, _| v.push(order[j] as usize));
                v.sort();
                v
            })
            .collect()
    }

    proptest! {
        #[test]
        fn grid_equals_brute_force(
            pts in prop::collection::vec((0.0f32..3.0, 0.0f32..2.0), 1..300),
            h in 0.05f32..1.5,
        ) {
            let points: Vec<Vec2> = pts.iter().map(|&(x, y)| Vec2::new(x, y)).collect();
            for sub in [1, 2] {
                let found = grid_neighbours(&points, Vec2::ZERO, Vec2::new(3.0, 2.0), h, sub);
                for (i, p) in points.iter().enumerate() {
                    prop_assert_eq!(&found[i], &brute(&points, *p, h));
                }
            }
        }
    }

    proptest! {
        /// A grid fitted to a cluster: the same sorted order as the full grid,
        /// queries from anywhere (inside, beside, far outside: wall particles)
        /// equal brute force, and the half-stencil finds every pair once.
        #[test]
        fn fitted_grid_keeps_the_order_and_finds_every_neighbour(
            pts in prop::collection::vec((0.0f32..1.0, 0.0f32..1.0), 1..200),
            box_min in (0.0f32..2.0, 0.0f32..1.0),
            box_size in (0.01f32..1.0, 0.01f32..1.0),
            queries in prop::collection::vec((-0.5f32..3.5, -0.5f32..2.5), 1..50),
            h in 0.05f32..0.8,
        ) {
            let points: Vec<Vec2> = pts
                .iter()
                .map(|&(x, y)| Vec2::new(box_min.0 + x * box_size.0, box_min.1 + y * box_size.1))
                .collect();
            let max = Vec2::new(3.0, 2.0);
            for sub in [1, 2] {
                let full = CellGrid::subdivided(Vec2::ZERO, max, h, sub);
                // The order, also with points exactly on cell boundaries. (Their
                // neighbours are not compared: a pair within f32 rounding of the
                // radius may land two cells apart in any grid, as the kernels
                // vanish there.)
                let cell = h / sub as f32;
                let on = |lo: f32, size: f32, k: usize| {
                    (((lo / cell).ceil() + k as f32) * cell).min(lo + size)
                };
                let mut edges = points.clone();
                edges.extend((0..40).map(|k| {
                    Vec2::new(on(box_min.0, box_size.0, k % 7), on(box_min.1, box_size.1, k / 7))
                }));
                for pts in [&points, &edges] {
                    let (mut g_full, mut g_fit) = (full.clone(), full.clone());
                    let (mut order_full, mut order_fit) = (Vec::new(), Vec::new());
                    g_full.sort(pts, &mut order_full);
                    g_fit.fit_and_sort(pts, &mut order_fit);
                    prop_assert_eq!(order_fit, order_full);
                }
                let mut fitted = full.clone();
                let mut order = Vec::new();
                fitted.fit_and_sort(&points, &mut order);
                let mut sorted = Vec::new();
                gather(&points, &order, &mut sorted);
                let all = points.iter().copied().chain(queries.iter().map(|&(x, y)| Vec2::new(x, y)));
                for q in all {
                    let mut v = Vec::new();
                    fitted.for_each_neighbour(q, &sorted, |j, _| v.push(order[j] as usize));
                    v.sort();
                    prop_assert_eq!(v, brute(&points, q, h));
                }
                let mut found = sorted_forward_pairs(&fitted, &points, &order, h);
                found.sort();
                prop_assert_eq!(found, brute_pairs(&points, h));
            }
        }
    }

    /// Unordered pairs {a, b} (original indices, a < b) found by the forward
    /// half-stencil, in the order found.
    fn forward_pairs(points: &[Vec2], max: Vec2, h: f32, sub: usize) -> Vec<(usize, usize)> {
        let mut g = CellGrid::subdivided(Vec2::ZERO, max, h, sub);
        let mut order = Vec::new();
        g.sort(points, &mut order);
        sorted_forward_pairs(&g, points, &order, h)
    }

    /// [`forward_pairs`] of a grid sorted with `order`.
    fn sorted_forward_pairs(
        g: &CellGrid,
        points: &[Vec2],
        order: &[u32],
        h: f32,
    ) -> Vec<(usize, usize)> {
        let mut sorted = Vec::new();
        gather(points, order, &mut sorted);
        let mut pairs = Vec::new();
        for (i, &p) in sorted.iter().enumerate() {
            for r in g.forward_ranges(p, i) {
                for j in r {
                    if (p - sorted[j]).length_squared() < h * h {
                        let (a, b) = (order[i] as usize, order[j] as usize);
                        pairs.push((a.min(b), a.max(b)));
                    }
                }
            }
        }
        pairs
    }

    /// Unordered pairs {a, b} (a < b) closer than `h`, by brute force, sorted.
    fn brute_pairs(points: &[Vec2], h: f32) -> Vec<(usize, usize)> {
        let mut expected = Vec::new();
        for a in 0..points.len() {
            for b in a + 1..points.len() {
                if (points[a] - points[b]).length_squared() < h * h {
                    expected.push((a, b));
                }
            }
        }
        expected
    }

    proptest! {
        #[test]
        fn forward_ranges_find_each_pair_exactly_once(
            pts in prop::collection::vec((-0.2f32..3.2, -0.2f32..2.2), 1..300),
            h in 0.05f32..1.5,
        ) {
            let points: Vec<Vec2> = pts.iter().map(|&(x, y)| Vec2::new(x, y)).collect();
            let expected = brute_pairs(&points, h);
            for sub in [1, 2] {
                let mut found = forward_pairs(&points, Vec2::new(3.0, 2.0), h, sub);
                found.sort();
                prop_assert_eq!(&found, &expected);
            }
        }

        #[test]
        fn bands_partition_particles_and_same_parity_writes_are_disjoint(
            pts in prop::collection::vec((0.0f32..3.0, 0.0f32..2.0), 0..300),
            h in 0.05f32..1.5,
            rows in 1usize..6,
        ) {
            let points: Vec<Vec2> = pts.iter().map(|&(x, y)| Vec2::new(x, y)).collect();
            let mut g = CellGrid::subdivided(Vec2::ZERO, Vec2::new(3.0, 2.0), h, 2);
            g.sort(&points, &mut Vec::new());
            let bands = g.bands(rows);
            let mut next = 0;
            for b in &bands {
                prop_assert_eq!(b.own.start, next);
                prop_assert!(b.own.start == b.write.start && b.own.end <= b.write.end);
                next = b.own.end;
            }
            prop_assert_eq!(next, points.len());
            for w in bands.windows(3) {
                prop_assert!(w[0].write.end <= w[2].write.start);
                prop_assert!(w[0].around.end <= w[2].around.start);
            }
            // Every neighbour of a particle lies in its band's neighbourhood range.
            for b in &bands {
                prop_assert!(b.around.start <= b.own.start && b.write.end <= b.around.end);
            }
            // Every forward range of a particle lies in its band's write range.
            let mut sorted = Vec::new();
            let mut order = Vec::new();
            g.sort(&points, &mut order);
            gather(&points, &order, &mut sorted);
            for b in &bands {
                for i in b.own.clone() {
                    for r in g.forward_ranges(sorted[i], i) {
                        prop_assert!(r.is_empty() || (r.start >= b.write.start && r.end <= b.write.end));
                    }
                    for r in g.neighbour_ranges(sorted[i]) {
                        prop_assert!(r.is_empty() || (r.start >= b.around.start && r.end <= b.around.end));
                    }
                }
            }
        }
    }

    proptest! {
        #[test]
        fn periodic_images_give_the_minimum_image_pairs(
            pts in prop::collection::vec((0.0f32..1.0, 0.0f32..2.0), 1..300),
            width in 2.0f32..3.0,
            h in 0.05f32..1.0,
        ) {
            let max = Vec2::new(width, 2.0);
            let points: Vec<Vec2> = pts.iter().map(|&(x, y)| wrap_x(Vec2::new(x * width, y), width)).collect();
            let pad = Vec2::splat(h);
            let mut grid = CellGrid::subdivided(-pad, max + pad, h, 2);
            let mut order = Vec::new();
            grid.sort(&points, &mut order);
            let mut sorted = Vec::new();
            gather(&points, &order, &mut sorted);
            let mut images = PeriodicImages::new(width, h, grid.clone());
            images.build(&sorted);
            for (i, &p) in sorted.iter().enumerate() {
                let mut found = Vec::new();
                grid.for_each_neighbour(p, &sorted, |j, _| found.push(order[j] as usize));
                for r in images.ranges_near(p).into_iter().flatten() {
                    for k in r {
                        if (p - images.x[k]).length_squared() < h * h {
                            found.push(order[images.source[k] as usize] as usize);
                        }
                    }
                }
                found.sort();
                // Brute force over the minimum image of every separation. The
                // image and the brute force round p − (q − width) and (p − q) + width
                // differently, so a pair within f32 rounding of the radius may go
                // either way (harmless: the kernels vanish at r = h).
                let within = |f: f32| -> Vec<usize> {
                    (0..points.len())
                        .filter(|&j| {
                            let mut d = p - points[j];
                            d.x -= width * (d.x / width).round();
                            d.length_squared() < f * h * h
                        })
                        .collect()
                };
                let (inner, outer) = (within(1.0 - 1e-5), within(1.0 + 1e-5));
                prop_assert!(
                    inner.iter().all(|j| found.contains(j)) && found.iter().all(|j| outer.contains(j)),
                    "particle {} at {}: found {:?}, expected {:?} (up to {:?})",
                    order[i], p, found, inner, outer
                );
            }
        }
    }

    #[test]
    fn wrap_stays_in_the_box() {
        for x in [-1e-9f32, -0.5, 0.0, 0.999_999_9, 1.0, 2.5, -3.25] {
            let w = wrap_x(Vec2::new(x, 0.0), 1.0).x;
            assert!((0.0..1.0).contains(&w), "{x} -> {w}");
        }
    }

    #[test]
    fn cell_edges_and_domain_corners() {
        // Points exactly on cell boundaries, on the domain corners and outside
        // the grid (clamped) must still find exactly the brute-force set.
        let h = 0.25;
        let mut points = Vec::new();
        for i in 0..=12 {
            for j in 0..=8 {
                points.push(Vec2::new(i as f32 * h, j as f32 * h));
            }
        }
        points.extend([
            Vec2::new(0.0, 0.0),
            Vec2::new(3.0, 2.0),
            Vec2::new(3.0, 0.0),
            Vec2::new(0.0, 2.0),
            Vec2::new(-0.1, 1.0),
            Vec2::new(3.2, 2.3),
            Vec2::new(1.0 + 1e-7, 0.5 - 1e-7),
        ]);
        for sub in [1, 2] {
            let found = grid_neighbours(&points, Vec2::ZERO, Vec2::new(3.0, 2.0), h, sub);
            for (i, p) in points.iter().enumerate() {
                assert_eq!(
                    found[i],
                    brute(&points, *p, h),
                    "point {i} at {p}, sub {sub}"
                );
            }
        }
    }

    #[test]
    fn gather_copies_through_the_order_serially_and_in_parallel() {
        for n in [500, PARALLEL_FROM + 500] {
            let src: Vec<u32> = (0..n as u32)
                .map(|i| i.wrapping_mul(2_654_435_761))
                .collect();
            // A permutation with long and short jumps.
            let order: Vec<u32> = (0..n as u32).map(|k| (k * 7919) % n as u32).collect();
            let mut dst = vec![0; 3];
            gather(&src, &order, &mut dst);
            let want: Vec<u32> = order.iter().map(|&i| src[i as usize]).collect();
            assert_eq!(dst, want, "{n} elements");
        }
    }

    #[test]
    fn sort_is_stable_permutation() {
        // Below and above the count from which the cells are found in parallel.
        for n in [500, PARALLEL_FROM + 500] {
            let pts: Vec<Vec2> = (0..n)
                .map(|i| Vec2::new((i * 37 % 101) as f32 / 50.0, (i * 11 % 43) as f32 / 30.0))
                .collect();
            let mut g = CellGrid::new(Vec2::ZERO, Vec2::new(2.0, 1.5), 0.2);
            let mut order = Vec::new();
            g.sort(&pts, &mut order);
            // The stable sort by row-major cell, and the cells' starts.
            let cell = |p: Vec2| {
                let (cx, cy) = g.coords(p);
                cy * g.dims().0 + cx
            };
            let mut want: Vec<u32> = (0..n as u32).collect();
            want.sort_by_key(|&i| cell(pts[i as usize]));
            assert_eq!(order, want, "{n} points");
            let starts = g.cell_starts();
            for (k, &i) in order.iter().enumerate() {
                let c = cell(pts[i as usize]);
                assert!(
                    (starts[c]..starts[c + 1]).contains(&(k as u32)),
                    "{n} points"
                );
            }
        }
    }
}
