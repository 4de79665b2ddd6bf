//! Exact voxel traversal of a segment (Amanatides & Woo, 1987), chunk by chunk.

use nalgebra::Point3;

use crate::VoxelKey;
use crate::chunk::CHUNK_BITS;

/// The voxel walk of one segment, advanced one chunk at a time.
///
/// The walk visits every voxel from the voxel of `start` up to, **excluding**, the voxel of
/// `end`. Every crossing of a voxel boundary along one axis is an event at the segment
/// parameter `t = (b − o)·(1/d)` of that boundary `b` (in voxel units, computed from the
/// boundary coordinate, never accumulated), and the walk takes the events in order of `t`,
/// ties stepping x before y before z. An axis stops once it reaches the end voxel's
/// coordinate, so the walk takes exactly the Manhattan distance between the two keys in steps
/// and rounding can never make it run away.
///
/// The state after each step depends only on the current voxel, so a chunk (or a larger
/// cell) can be left in one jump ([`skip_cell`](Self::skip_cell)) without visiting its voxels
/// and the rest of the walk is the same, bit for bit: this is what lets each integration
/// shard walk in full only the chunks it owns.
#[derive(Clone, Debug)]
pub(crate) struct SegmentWalk {
    /// Current voxel.
    cur: [i32; 3],
    /// End voxel.
    last: [i32; 3],
    /// Direction of travel per axis (−1, 0, 1).
    step: [i32; 3],
    /// Coordinate of the next boundary per axis (voxel units).
    bnd: [f64; 3],
    /// Start point (voxel units).
    o: [f64; 3],
    /// `d = end − start` per axis (voxel units).
    d: [f64; 3],
    /// `1 / d` per axis (0 for an axis that does not move).
    inv: [f64; 3],
    /// Parameter of the next boundary crossing per axis; infinite for an axis at the end.
    t: [f64; 3],
    /// Steps left to the end voxel.
    steps_left: u32,
}

impl SegmentWalk {
    /// The walk from `start` to `end` (world frame, metres) at `inv_res = 1 / resolution`.
    #[inline(always)]
    pub fn new(start: &Point3<f64>, end: &Point3<f64>, inv_res: f64) -> Self {
        let o = [start.x * inv_res, start.y * inv_res, start.z * inv_res];
        let e = [end.x * inv_res, end.y * inv_res, end.z * inv_res];
        let cur = [floor_i32(o[0]), floor_i32(o[1]), floor_i32(o[2])];
        let last = [floor_i32(e[0]), floor_i32(e[1]), floor_i32(e[2])];
        let mut w = Self {
            cur,
            last,
            step: [0; 3],
            bnd: [0.0; 3],
            o,
            d: [e[0] - o[0], e[1] - o[1], e[2] - o[2]],
            inv: [0.0; 3],
            t: [f64::INFINITY; 3],
            // In i64: keys that saturated at the i32 range cannot overflow (integration only
            // passes points far inside it).
            steps_left: u32::try_from(
                (0..3)
                    .map(|a| (last[a] as i64 - cur[a] as i64).unsigned_abs())
                    .sum::<u64>(),
            )
            .unwrap_or(u32::MAX),
        };
        for a in 0..3 {
            if last[a] != cur[a] {
                // floor(o) != floor(e), so d != 0.
                let s = if last[a] > cur[a] { 1 } else { -1 };
                w.step[a] = s;
                w.inv[a] = 1.0 / w.d[a];
                w.bnd[a] = (cur[a] + i32::from(s > 0)) as f64;
                w.t[a] = (w.bnd[a] - o[a]) * w.inv[a];
            }
        }
        w
    }

    /// The chunk of the current voxel, or `None` once the walk has reached the end voxel.
    #[inline(always)]
    pub fn chunk(&self) -> Option<crate::key::ChunkKey> {
        (self.steps_left > 0).then(|| self.key().chunk())
    }

    #[inline(always)]
    fn key(&self) -> VoxelKey {
        VoxelKey::new(self.cur[0], self.cur[1], self.cur[2])
    }

    /// Walks the current chunk: records the index in the chunk of each voxel from the current
    /// one in `run` and returns once the walk has left the chunk or reached the end voxel.
    /// Leaves `run` empty once the walk is done.
    ///
    /// Not inlined: the loop's state then lives in registers, whatever the caller holds.
    #[inline(never)]
    pub fn run_chunk(&mut self, run: &mut ChunkRun) {
        run.len = 0;
        if self.steps_left == 0 {
            return;
        }
        // The state in locals (registers) for the loop, written back once at the end.
        let mut w = Lane {
            cur: self.cur,
            bnd: self.bnd,
            t: self.t,
        };
        let fixed = Fixed {
            ck: [
                self.cur[0] >> CHUNK_BITS,
                self.cur[1] >> CHUNK_BITS,
                self.cur[2] >> CHUNK_BITS,
            ],
            step: self.step,
            fstep: [
                self.step[0] as f64,
                self.step[1] as f64,
                self.step[2] as f64,
            ],
            last: self.last,
            o: self.o,
            inv: self.inv,
        };
        let mut steps_left = self.steps_left;
        let mut idx = self.key().index_in_chunk() as isize;
        let mut len = 0usize;
        loop {
            // A walk moves monotonically along each axis, so it visits at most `MAX_RUN`
            // voxels of one chunk: the mask never wraps.
            run.index[len & (RUN_CAPACITY - 1)] = idx as u16;
            len += 1;
            steps_left -= 1;
            let left = if w.t[0] <= w.t[1] && w.t[0] <= w.t[2] {
                w.advance::<0>(&fixed, &mut idx)
            } else if w.t[1] <= w.t[2] {
                w.advance::<1>(&fixed, &mut idx)
            } else {
                w.advance::<2>(&fixed, &mut idx)
            };
            if left || steps_left == 0 {
                break;
            }
        }
        run.len = len;
        self.steps_left = steps_left;
        self.cur = w.cur;
        self.bnd = w.bnd;
        self.t = w.t;
    }

    /// Leaves the current chunk without visiting its voxels, in constant time: the state
    /// afterwards is exactly the one [`run_chunk`](Self::run_chunk) reaches.
    ///
    /// The walk leaves the chunk at the first (by `t`, then by axis) of the axes' chunk-exit
    /// crossings; every other axis has by then taken exactly its crossings that come before
    /// that one in the same order, which is found from an estimate of the position and checked
    /// against the crossing parameters the step walk computes.
    #[inline(never)]
    pub fn skip_chunk(&mut self) {
        self.skip_cell::<CHUNK_BITS>();
    }

    /// Leaves the current cell of `2^BITS` voxels per side (aligned like chunks) without
    /// visiting its voxels, in constant time, like [`skip_chunk`](Self::skip_chunk).
    #[inline(never)]
    pub fn skip_cell<const BITS: u32>(&mut self) {
        if self.steps_left == 0 {
            return;
        }
        let exit = [
            self.cell_exit::<0, BITS>(),
            self.cell_exit::<1, BITS>(),
            self.cell_exit::<2, BITS>(),
        ];
        let [t0, t1, t2] = exit;
        let axis = if t0 <= t1 && t0 <= t2 {
            0
        } else if t1 <= t2 {
            1
        } else {
            2
        };
        let t_exit = exit[axis];
        if t_exit == f64::INFINITY {
            // The end voxel is in this chunk.
            self.cur = self.last;
            self.steps_left = 0;
            return;
        }
        let moved = self.settle::<0, BITS>(axis, t_exit)
            + self.settle::<1, BITS>(axis, t_exit)
            + self.settle::<2, BITS>(axis, t_exit);
        self.steps_left = self.steps_left.saturating_sub(moved);
    }

    /// Parameter of the crossing that takes axis `A` out of the current cell; infinite when
    /// the end voxel's coordinate is inside it.
    #[inline(always)]
    fn cell_exit<const A: usize, const BITS: u32>(&self) -> f64 {
        let s = self.step[A];
        let lo = (self.cur[A] >> BITS) << BITS;
        let hi = lo + (1 << BITS) - 1;
        if s > 0 && self.last[A] > hi {
            ((hi + 1) as f64 - self.o[A]) * self.inv[A]
        } else if s < 0 && self.last[A] < lo {
            (lo as f64 - self.o[A]) * self.inv[A]
        } else {
            f64::INFINITY
        }
    }

    /// Moves axis `A` over every crossing that comes before the cell exit (`t_exit` on axis
    /// `exit_axis`, which itself crosses); returns the number of steps taken.
    #[inline(always)]
    fn settle<const A: usize, const BITS: u32>(&mut self, exit_axis: usize, t_exit: f64) -> u32 {
        let s = self.step[A];
        let c0 = self.cur[A];
        if s == 0 || c0 == self.last[A] {
            return 0;
        }
        let lo = (c0 >> BITS) << BITS;
        let hi = lo + (1 << BITS) - 1;
        let c = if A == exit_axis {
            if s > 0 { hi + 1 } else { lo - 1 }
        } else {
            // The crossing into voxel `c` is at boundary `c` (s > 0) or `c + 1` (s < 0).
            let before = |c: i32| {
                let b = if s > 0 { c } else { c + 1 };
                let t = (b as f64 - self.o[A]) * self.inv[A];
                t < t_exit || (t == t_exit && A < exit_axis)
            };
            // The voxels the axis can reach inside the cell, and the voxel of the segment's
            // point at `t_exit` as the estimate (saturating cast).
            let (near, far) = if s > 0 {
                (c0, hi.min(self.last[A]))
            } else {
                (lo.max(self.last[A]), c0)
            };
            let limit = if s > 0 { far } else { near };
            let p = self.o[A] + t_exit * self.d[A];
            let guess = floor_i32(p);
            let frac = p - guess as f64;
            let mut c = guess.clamp(near, far);
            if c != guess || frac <= SETTLE_MARGIN || frac >= 1.0 - SETTLE_MARGIN {
                // Near a boundary, or clamped: decide with the step walk's own crossing
                // parameters, which makes any estimate exact.
                while c != c0 && !before(c) {
                    c -= s;
                }
                while c != limit && before(c + s) {
                    c += s;
                }
            }
            c
        };
        self.cur[A] = c;
        self.bnd[A] = (c + i32::from(s > 0)) as f64;
        self.t[A] = if c == self.last[A] {
            f64::INFINITY
        } else {
            (self.bnd[A] - self.o[A]) * self.inv[A]
        };
        (c - c0).unsigned_abs()
    }
}

/// The per-step state of [`SegmentWalk::run_chunk`], kept in registers.
struct Lane {
    cur: [i32; 3],
    bnd: [f64; 3],
    t: [f64; 3],
}

/// What [`SegmentWalk::run_chunk`] reads but does not change.
struct Fixed {
    ck: [i32; 3],
    step: [i32; 3],
    fstep: [f64; 3],
    last: [i32; 3],
    o: [f64; 3],
    inv: [f64; 3],
}

impl Lane {
    /// One step along axis `A`; whether the walk left chunk `f.ck`.
    #[inline(always)]
    fn advance<const A: usize>(&mut self, f: &Fixed, idx: &mut isize) -> bool {
        self.cur[A] += f.step[A];
        self.bnd[A] += f.fstep[A];
        self.t[A] = if self.cur[A] == f.last[A] {
            f64::INFINITY
        } else {
            (self.bnd[A] - f.o[A]) * f.inv[A]
        };
        *idx += (f.step[A] as isize) << (CHUNK_BITS as usize * A);
        (self.cur[A] >> CHUNK_BITS) != f.ck[A]
    }
}

/// `x.floor() as i32` (saturating, NaN to 0) without a call into libm: the default x86-64
/// target has no rounding instruction.
#[inline(always)]
pub(crate) fn floor_i32(x: f64) -> i32 {
    let t = x as i32;
    t.saturating_sub(i32::from(x < t as f64))
}

/// How far (voxel units) the estimated position at a cell exit must be from a voxel boundary
/// for [`SegmentWalk::skip_cell`] to trust its voxel without checking the crossing parameters.
/// The estimate and the parameters differ by rounding only: below 1e-6 voxels even at the
/// largest coordinates integration accepts (1e9 voxels), so this margin is conservative.
const SETTLE_MARGIN: f64 = 1e-4;

/// Voxels one walk visits in one chunk at most: it moves monotonically along each axis.
pub(crate) const MAX_RUN: usize = 3 * ((1 << CHUNK_BITS) - 1) + 1;
/// Capacity of a [`ChunkRun`] (a power of two above [`MAX_RUN`]).
const RUN_CAPACITY: usize = 32;
const _: () = assert!(RUN_CAPACITY >= MAX_RUN && RUN_CAPACITY.is_power_of_two());

/// The voxels a walk visited in one chunk, as indices in the chunk, in walk order.
#[derive(Clone, Debug)]
pub(crate) struct ChunkRun {
    index: [u16; RUN_CAPACITY],
    len: usize,
}

impl ChunkRun {
    pub fn new() -> Self {
        Self {
            index: [0; RUN_CAPACITY],
            len: 0,
        }
    }

    /// The indices in the chunk, in walk order.
    #[inline(always)]
    pub fn indices(&self) -> &[u16] {
        &self.index[..self.len.min(RUN_CAPACITY)]
    }
}

/// Calls `visit` for every voxel the segment `start → end` passes through, in order from the
/// voxel of `start`, **excluding** the voxel of `end` (the walk of [`SegmentWalk`]). Returns
/// the number of voxels visited.
///
/// Both points are in the world frame; `inv_res` is `1 / resolution`.
pub(crate) fn walk_segment(
    start: &Point3<f64>,
    end: &Point3<f64>,
    inv_res: f64,
    mut visit: impl FnMut(VoxelKey),
) -> usize {
    let mut w = SegmentWalk::new(start, end, inv_res);
    let mut run = ChunkRun::new();
    let mut n = 0;
    while let Some(ck) = w.chunk() {
        w.run_chunk(&mut run);
        for &i in run.indices() {
            visit(ck.voxel(i as usize));
        }
        n += run.indices().len();
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floor_matches_std() {
        for x in [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            2.999,
            -2.999,
            1e9,
            -1e9,
            3e9,
            -3e9,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            -2147483648.5,
            2147483647.5,
        ] {
            assert_eq!(floor_i32(x), x.floor() as i32, "{x}");
        }
    }

    #[test]
    fn axis_aligned_walk() {
        let mut keys = Vec::new();
        walk_segment(
            &Point3::new(0.05, 0.05, 0.05),
            &Point3::new(0.55, 0.05, 0.05),
            10.0,
            |k| keys.push(k),
        );
        assert_eq!(keys.len(), 5);
        for (i, k) in keys.iter().enumerate() {
            assert_eq!(*k, VoxelKey::new(i as i32, 0, 0));
        }
    }

    #[test]
    fn same_voxel_visits_nothing() {
        let n = walk_segment(
            &Point3::new(0.01, 0.01, 0.01),
            &Point3::new(0.09, 0.02, 0.03),
            10.0,
            |_| panic!("no voxel"),
        );
        assert_eq!(n, 0);
    }

    /// A deterministic generator for the tests.
    fn xorshift(state: &mut u64) -> f64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Parity of the cell of `2^level` chunks per side holding chunk `c`.
    fn cell_parity(c: crate::key::ChunkKey, level: u32) -> i32 {
        ((c.x >> level) + (c.y >> level) + (c.z >> level)).rem_euclid(2)
    }

    /// Walks `a → b` visiting only the chunks whose cell of `2^level` chunks has one parity,
    /// skipping the others cell by cell.
    fn walk_parity(
        a: &Point3<f64>,
        b: &Point3<f64>,
        inv_res: f64,
        parity: i32,
        level: u32,
    ) -> Vec<VoxelKey> {
        let mut w = SegmentWalk::new(a, b, inv_res);
        let mut run = ChunkRun::new();
        let mut got = Vec::new();
        while let Some(c) = w.chunk() {
            if cell_parity(c, level) == parity {
                w.run_chunk(&mut run);
                assert!(!run.indices().is_empty() && run.indices().len() <= MAX_RUN);
                got.extend(run.indices().iter().map(|&i| c.voxel(i as usize)));
            } else {
                match level {
                    0 => w.skip_chunk(),
                    1 => w.skip_cell::<{ CHUNK_BITS + 1 }>(),
                    _ => w.skip_cell::<{ CHUNK_BITS + 2 }>(),
                }
            }
        }
        assert_eq!(w.steps_left, 0);
        assert_eq!(w.key(), VoxelKey::from_point(b, 1.0 / inv_res));
        got
    }

    /// Skipping chunks (in constant time) leaves the rest of the walk exactly as stepping
    /// through them does: random segments, and segments on a lattice that makes crossings tie
    /// (through voxel edges and corners).
    #[test]
    fn skipped_chunks_do_not_change_the_walk() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        for case in 0..6000 {
            let lattice = case % 2 == 1;
            // Near the origin, and far from it (1e6 and 1e8 voxels) where rounding is coarse.
            let offset = [0.0, 1e6, -1e8][case % 3];
            let mut coord = || {
                let u = xorshift(&mut state);
                offset
                    + if lattice {
                        // Half-voxel lattice at resolution 1: many exact ties.
                        ((u * 160.0).floor() - 80.0) * 0.5
                    } else {
                        u * 40.0 - 20.0
                    }
            };
            let a = Point3::new(coord(), coord(), coord());
            let b = Point3::new(coord(), coord(), coord());
            let inv_res = if lattice { 1.0 } else { 10.0 };
            let mut all = Vec::new();
            walk_segment(&a, &b, inv_res, |k| all.push(k));
            for (parity, level) in [(0, 0), (1, 0), (0, 1), (1, 1), (0, 2), (1, 2)] {
                let expect: Vec<_> = all
                    .iter()
                    .copied()
                    .filter(|k| cell_parity(k.chunk(), level) == parity)
                    .collect();
                assert_eq!(
                    walk_parity(&a, &b, inv_res, parity, level),
                    expect,
                    "{a} -> {b}, level {level}"
                );
            }
        }
    }
}
