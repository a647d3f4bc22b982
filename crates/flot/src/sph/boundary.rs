//! Wall particles around the domain, in their own static cell grid: density
//! contribution as Akinci et al. (2012), pressure extrapolated from the fluid as
//! Adami, Hu & Adams (2012).

use crate::kernels::Kernel;
use crate::lanes::Lanes;
use crate::neighbours::{CellGrid, gather};
use crate::scene::Domain;
use glam::Vec2;

/// Fixed boundary particles: enough layers outside each wall to give a fluid
/// particle at the wall a full kernel neighbourhood.
#[derive(Debug, Clone)]
pub struct Boundary {
    /// Positions, sorted by cell of `grid`.
    pub x: Vec<Vec2>,
    /// Cell grid over the padded domain, same cell size as the fluid grid.
    pub grid: CellGrid,
    /// Positions and masses ρ₀·Vᵦ (Akinci's Ψᵦ(ρ₀)) for the SIMD loops; `p_over_rho2` holds pᵦ/ρᵦ² of the
    /// extrapolated wall pressure and `inv_rho` 1/ρᵦ (inverse equation of state),
    /// both recomputed every step.
    pub lanes: Lanes,
    /// Points farther than this from the box walls see no wall particle (the
    /// domain shrunk by the search radius); none when there are no walls.
    inner: Option<(Vec2, Vec2)>,
    /// Periodic in x: (copy, source) sorted indices of the wall particles beyond
    /// x = 0 or x = width, periodic copies of those inside, which take their
    /// source's pressure and velocity.
    pub images: Vec<(u32, u32)>,
}

impl Boundary {
    /// No wall particles (clamp-only walls).
    pub fn empty(domain: &Domain, h: f32) -> Self {
        let pad = Vec2::splat(h);
        let mut grid = CellGrid::subdivided(-pad, domain.max() + pad, h, super::GRID_SUB);
        grid.sort(&[], &mut Vec::new());
        let mut lanes = Lanes::default();
        lanes.load(&[], &[], &[]);
        Boundary {
            x: Vec::new(),
            grid,
            lanes,
            inner: None,
            images: Vec::new(),
        }
    }

    /// Layers of particles at spacing `s` outside the four walls; with
    /// `periodic_x`, outside the floor and the ceiling only, on a lattice that
    /// tiles the width and continues one support radius beyond each side as
    /// periodic copies (see [`Boundary::images`]).
    ///
    /// Volume: Akinci et al. (2012, eq. 4) set Vᵦ = 1/Σₖ W(xᵦ − xₖ) over wall particles,
    /// which is right for a single layer. With several full layers that sum misses the
    /// (empty) fluid side and would over-weight the inner layer, so each particle gets
    /// the lattice volume instead: Vᵦ = 1/Σ over the infinite lattice, the same
    /// normalisation as the fluid, so a fluid particle at a wall sees exactly ρ₀.
    pub fn new<K: Kernel>(
        domain: &Domain,
        s: f32,
        k: &K,
        rest_density: f32,
        periodic_x: bool,
    ) -> Self {
        let h = k.support();
        let layers = (h / s).ceil() as usize;
        let (w, ht) = (domain.width, domain.height);
        let t = layers as f32 * s;
        let mut pts = Vec::new();
        // Source (unsorted index) of each periodic copy.
        let mut copies: Vec<(usize, usize)> = Vec::new();
        if periodic_x {
            let nx = ((w / s).round() as usize).max(1);
            let dx = w / nx as f32;
            let extra = (h / dx).ceil() as isize;
            for l in 0..layers {
                let off = (l as f32 + 0.5) * s;
                let first = pts.len();
                for i in -extra..nx as isize + extra {
                    let x = (i as f32 + 0.5) * dx;
                    let at = pts.len();
                    pts.push(Vec2::new(x, -off));
                    pts.push(Vec2::new(x, ht + off));
                    if !(0..nx as isize).contains(&i) {
                        let src = first + 2 * (i.rem_euclid(nx as isize) + extra) as usize;
                        copies.push((at, src));
                        copies.push((at + 1, src + 1));
                    }
                }
            }
        } else {
            // Floor and ceiling rows span the corners as well.
            let nx = (((w + 2.0 * t) / s).round() as usize).max(1);
            let dx = (w + 2.0 * t) / nx as f32;
            for l in 0..layers {
                let off = (l as f32 + 0.5) * s;
                for i in 0..nx {
                    let x = -t + (i as f32 + 0.5) * dx;
                    pts.push(Vec2::new(x, -off));
                    pts.push(Vec2::new(x, ht + off));
                }
            }
            let ny = ((ht / s).round() as usize).max(1);
            let dy = ht / ny as f32;
            for l in 0..layers {
                let off = (l as f32 + 0.5) * s;
                for j in 0..ny {
                    let y = (j as f32 + 0.5) * dy;
                    pts.push(Vec2::new(-off, y));
                    pts.push(Vec2::new(w + off, y));
                }
            }
        }
        let lattice = super::lattice_sum(k, s, s);
        let m = rest_density / lattice;
        // Same geometry as the fluid grid, so one `neighbour_ranges` call serves both;
        // wall particles beyond the grid are clamped into its border cells.
        let pad = Vec2::splat(h);
        let mut grid = CellGrid::subdivided(-pad, domain.max() + pad, h, super::GRID_SUB);
        let mut order = Vec::new();
        grid.sort(&pts, &mut order);
        let mut sorted = Vec::new();
        gather(&pts, &order, &mut sorted);
        let n = sorted.len();
        let mut slot = vec![0u32; n];
        for (k, &o) in order.iter().enumerate() {
            slot[o as usize] = k as u32;
        }
        let images = copies
            .iter()
            .map(|&(c, src)| (slot[c], slot[src]))
            .collect();
        // Without side walls nothing is near a wall in x.
        let inner = if periodic_x {
            (
                Vec2::new(f32::NEG_INFINITY, h),
                Vec2::new(f32::INFINITY, domain.height - h),
            )
        } else {
            (Vec2::splat(h), domain.max() - Vec2::splat(h))
        };
        let mass = vec![m; n];
        let mut lanes = Lanes::default();
        lanes.load(&sorted, &vec![Vec2::ZERO; n], &mass);
        let mut b = Boundary {
            x: sorted,
            grid,
            lanes,
            inner: Some(inner),
            images,
        };
        b.set_at_rest(rest_density);
        b
    }

    /// Every wall particle at rest: no pressure, density `rest_density`, no
    /// velocity (the state of those no fluid reaches).
    pub fn set_at_rest(&mut self, rest_density: f32) {
        let (n, l) = (self.x.len(), &mut self.lanes);
        l.p_over_rho2[..n].fill(0.0);
        l.inv_rho[..n].fill(1.0 / rest_density);
        l.vx[..n].fill(0.0);
        l.vy[..n].fill(0.0);
    }

    /// Copies pressure, density and velocity from each periodic copy's source.
    pub fn refresh_images(&mut self) {
        let l = &mut self.lanes;
        for &(c, src) in &self.images {
            let (c, src) = (c as usize, src as usize);
            l.p_over_rho2[c] = l.p_over_rho2[src];
            l.inv_rho[c] = l.inv_rho[src];
            l.vx[c] = l.vx[src];
            l.vy[c] = l.vy[src];
        }
    }
}

impl Boundary {
    /// Whether wall particles may lie within the search radius of a point that
    /// is at most `margin` (m) from `p`: false deep inside the fluid.
    #[inline(always)]
    pub fn may_reach(&self, p: Vec2, margin: f32) -> bool {
        self.inner.is_some_and(|(lo, hi)| {
            p.cmple(lo + Vec2::splat(margin)).any() || p.cmpge(hi - Vec2::splat(margin)).any()
        })
    }

    /// The wall-particle index ranges to search around `p`: `None` for a point
    /// deep inside the fluid (most of them), which skips the grid lookup. (Five
    /// empty ranges instead were built and copied through the stack for every
    /// particle: 2 ms of a 34 ms step at 100k, one thread.)
    #[inline(always)]
    pub fn ranges_near(
        &self,
        p: Vec2,
    ) -> Option<[std::ops::Range<usize>; 2 * crate::neighbours::MAX_REACH + 1]> {
        match self.inner {
            Some((lo, hi)) if p.cmple(lo).any() || p.cmpge(hi).any() => {
                Some(self.grid.neighbour_ranges(p))
            }
            _ => None,
        }
    }
}
