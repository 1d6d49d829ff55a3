//! The mobile robot's motion planner: A* (the `pathfinding` crate) over an occupancy grid of
//! the floor with obstacles inflated by the robot's radius, then line-of-sight smoothing.
//!
//! The robot is a disc of radius `robot_radius` on the floor; obstacles are discs (an object's
//! footprint: its bounding circle). A pose is *free* when the robot's disc overlaps no obstacle
//! and stays inside the floor's bounds. Guarantees, relied on by the tests:
//! - a grid cell is free only if *every* point of it is a free pose (obstacles are inflated by
//!   the robot radius plus half the cell diagonal), and diagonal moves need both orthogonal
//!   neighbours free, so every segment between consecutive A* waypoints is free;
//! - smoothing replaces a run of waypoints by one segment only if points every `step` along it
//!   are free with an extra `step / 2` of clearance, so the whole segment is free.
//!
//! The planned path is followed, not teleported: the harness drives along it.

use pathfinding::prelude::astar;

/// A disc on the floor: an obstacle's footprint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disc {
    /// Centre (x, y), metres.
    pub center: [f32; 2],
    /// Radius, metres.
    pub radius: f32,
}

/// An axis-aligned box on the floor (e.g. the storage tray the robot cannot drive over).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// Lower corner (x, y), metres.
    pub min: [f32; 2],
    /// Upper corner.
    pub max: [f32; 2],
}

impl Aabb {
    /// Distance from `p` to the box (0 inside).
    fn distance(&self, p: [f32; 2]) -> f32 {
        let dx = (self.min[0] - p[0]).max(p[0] - self.max[0]).max(0.0);
        let dy = (self.min[1] - p[1]).max(p[1] - self.max[1]).max(0.0);
        dx.hypot(dy)
    }
}

/// Why there is no path.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The start pose overlaps an obstacle or leaves the floor.
    #[error("the start {0:?} is not a free pose")]
    StartBlocked([f32; 2]),
    /// The goal pose overlaps an obstacle or leaves the floor.
    #[error("the goal {0:?} is not a free pose")]
    GoalBlocked([f32; 2]),
    /// No free pose within reach of the target is connected to the start.
    #[error("no collision-free pose within {reach} m of {target:?} is reachable from {from:?}")]
    Unreachable {
        /// Start.
        from: [f32; 2],
        /// What the robot must get within reach of.
        target: [f32; 2],
        /// The reach, metres.
        reach: f32,
    },
    /// Start and goal are free but not connected.
    #[error("no collision-free path from {from:?} to {to:?}")]
    NoPath {
        /// Start.
        from: [f32; 2],
        /// Goal.
        to: [f32; 2],
    },
}

/// The floor, its obstacles and the occupancy grid the planner searches.
#[derive(Debug, Clone)]
pub struct Planner {
    min: [f32; 2],
    max: [f32; 2],
    robot_radius: f32,
    obstacles: Vec<Disc>,
    boxes: Vec<Aabb>,
    cell: f32,
    cols: i32,
    rows: i32,
    free: Vec<bool>,
}

type Cell = (i32, i32);

/// Straight and diagonal move costs (10 and 14: octile distance in integers).
const STRAIGHT: u32 = 10;
const DIAGONAL: u32 = 14;

fn dist(a: [f32; 2], b: [f32; 2]) -> f32 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

impl Planner {
    /// A planner for a robot of `robot_radius` on the floor `[min, max]` among `obstacles`,
    /// with square cells of side `cell`.
    ///
    /// # Panics
    /// If `cell` or the floor is not positive.
    pub fn new(
        min: [f32; 2],
        max: [f32; 2],
        robot_radius: f32,
        obstacles: Vec<Disc>,
        cell: f32,
    ) -> Self {
        Self::with_boxes(min, max, robot_radius, obstacles, Vec::new(), cell)
    }

    /// [`Planner::new`] with box obstacles as well.
    ///
    /// # Panics
    /// If `cell` or the floor is not positive.
    #[expect(
        clippy::cast_possible_truncation,
        reason = "grid sizes of a few thousand cells"
    )]
    pub fn with_boxes(
        min: [f32; 2],
        max: [f32; 2],
        robot_radius: f32,
        obstacles: Vec<Disc>,
        boxes: Vec<Aabb>,
        cell: f32,
    ) -> Self {
        assert!(
            cell > 0.0 && max[0] > min[0] && max[1] > min[1],
            "a positive floor and cell"
        );
        let cols = ((max[0] - min[0]) / cell).ceil() as i32;
        let rows = ((max[1] - min[1]) / cell).ceil() as i32;
        let mut p = Self {
            min,
            max,
            robot_radius,
            obstacles,
            boxes,
            cell,
            cols,
            rows,
            free: Vec::new(),
        };
        p.free = p.rasterize();
        p
    }

    /// The occupancy grid: a cell is free iff `clearance(centre) >= half a diagonal` (every
    /// point of the cell is within half a diagonal of its centre). Computed obstacle by
    /// obstacle over the cells each can reach, with the same arithmetic as [`Self::clearance`]
    /// term by term (free iff every term clears), so it equals testing every cell against
    /// every obstacle.
    #[expect(
        clippy::cast_possible_truncation,
        reason = "grid indices of a few thousand cells"
    )]
    fn rasterize(&self) -> Vec<bool> {
        let half_diagonal = self.cell * std::f32::consts::FRAC_1_SQRT_2;
        let r = self.robot_radius;
        let mut free = vec![true; usize::try_from(self.cols * self.rows).expect("grid size")];
        let reach = r + half_diagonal + self.cell;
        let mut mark = |lo: [f32; 2], hi: [f32; 2], blocked: &dyn Fn([f32; 2]) -> bool| {
            let c0 = (((lo[0] - self.min[0]) / self.cell).floor() as i32).max(0);
            let c1 = (((hi[0] - self.min[0]) / self.cell).ceil() as i32).min(self.cols - 1);
            let r0 = (((lo[1] - self.min[1]) / self.cell).floor() as i32).max(0);
            let r1 = (((hi[1] - self.min[1]) / self.cell).ceil() as i32).min(self.rows - 1);
            for row in r0..=r1 {
                for col in c0..=c1 {
                    let i = usize::try_from(row * self.cols + col).expect("in the grid");
                    if free[i] && blocked(self.centre((col, row))) {
                        free[i] = false;
                    }
                }
            }
        };
        // The floor's edges.
        let walls = |p: [f32; 2]| {
            [
                p[0] - self.min[0],
                self.max[0] - p[0],
                p[1] - self.min[1],
                self.max[1] - p[1],
            ]
            .into_iter()
            .fold(f32::INFINITY, f32::min)
                - r
                < half_diagonal
        };
        let (min, max) = (self.min, self.max);
        mark(min, [max[0], min[1] + reach], &walls);
        mark([min[0], max[1] - reach], max, &walls);
        mark(min, [min[0] + reach, max[1]], &walls);
        mark([max[0] - reach, min[1]], max, &walls);
        for b in &self.boxes {
            let lo = [b.min[0] - reach, b.min[1] - reach];
            let hi = [b.max[0] + reach, b.max[1] + reach];
            mark(lo, hi, &|p| b.distance(p) - r < half_diagonal);
        }
        for o in &self.obstacles {
            let extent = o.radius + reach;
            let lo = [o.center[0] - extent, o.center[1] - extent];
            let hi = [o.center[0] + extent, o.center[1] + extent];
            mark(lo, hi, &|p| {
                dist(p, o.center) - o.radius - r < half_diagonal
            });
        }
        free
    }

    /// The smallest distance by which the robot at `p` could move and stay free: negative when
    /// `p` is not a free pose.
    pub fn clearance(&self, p: [f32; 2]) -> f32 {
        let r = self.robot_radius;
        let walls = [
            p[0] - self.min[0],
            self.max[0] - p[0],
            p[1] - self.min[1],
            self.max[1] - p[1],
        ]
        .into_iter()
        .fold(f32::INFINITY, f32::min)
            - r;
        let boxes = self
            .boxes
            .iter()
            .map(|b| b.distance(p) - r)
            .fold(walls, f32::min);
        self.obstacles
            .iter()
            .map(|o| dist(p, o.center) - o.radius - r)
            .fold(boxes, f32::min)
    }

    /// Whether the robot at `p` overlaps no obstacle and stays on the floor.
    pub fn is_free(&self, p: [f32; 2]) -> bool {
        self.clearance(p) >= 0.0
    }

    #[expect(clippy::cast_precision_loss, reason = "grid indices are small")]
    fn centre(&self, (c, r): Cell) -> [f32; 2] {
        [
            self.min[0] + (c as f32 + 0.5) * self.cell,
            self.min[1] + (r as f32 + 0.5) * self.cell,
        ]
    }

    #[expect(clippy::cast_possible_truncation, reason = "points on the floor")]
    fn cell_of(&self, p: [f32; 2]) -> Cell {
        (
            (((p[0] - self.min[0]) / self.cell).floor() as i32).clamp(0, self.cols - 1),
            (((p[1] - self.min[1]) / self.cell).floor() as i32).clamp(0, self.rows - 1),
        )
    }

    fn cell_free(&self, (c, r): Cell) -> bool {
        (0..self.cols).contains(&c)
            && (0..self.rows).contains(&r)
            && self.free[usize::try_from(r * self.cols + c).expect("in the grid")]
    }

    fn successors(&self, &(c, r): &Cell) -> Vec<(Cell, u32)> {
        let mut out = Vec::with_capacity(8);
        for (dc, dr) in [
            (1, 0),
            (-1, 0),
            (0, 1),
            (0, -1),
            (1, 1),
            (1, -1),
            (-1, 1),
            (-1, -1),
        ] {
            let next = (c + dc, r + dr);
            if !self.cell_free(next) {
                continue;
            }
            if dc != 0 && dr != 0 {
                // No corner cutting: the diagonal passes through both orthogonal neighbours.
                if !self.cell_free((c + dc, r)) || !self.cell_free((c, r + dr)) {
                    continue;
                }
                out.push((next, DIAGONAL));
            } else {
                out.push((next, STRAIGHT));
            }
        }
        out
    }

    /// Whether the straight segment `a -> b` is free (points every `step`, each with `step / 2`
    /// of extra clearance, so that the points between them are free too).
    #[expect(
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss,
        clippy::cast_precision_loss,
        reason = "a few hundred samples along a segment on the floor"
    )]
    pub fn segment_free(&self, a: [f32; 2], b: [f32; 2]) -> bool {
        let step = self.cell / 4.0;
        let n = (dist(a, b) / step).ceil().max(1.0) as usize;
        (0..=n).all(|i| {
            let t = i as f32 / n as f32;
            let p = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
            self.clearance(p) >= step / 2.0
        })
    }

    /// A collision-free path from `from` to `to`: waypoints from `from` to `to` inclusive, every
    /// segment free. Deterministic.
    pub fn plan(&self, from: [f32; 2], to: [f32; 2]) -> Result<Vec<[f32; 2]>, PlanError> {
        if !self.is_free(from) {
            return Err(PlanError::StartBlocked(from));
        }
        if !self.is_free(to) {
            return Err(PlanError::GoalBlocked(to));
        }
        if self.segment_free(from, to) {
            return Ok(vec![from, to]);
        }
        let no_path = PlanError::NoPath { from, to };
        // The endpoints join the grid at the nearest free cell a free segment reaches.
        let (Some(start), Some(goal)) = (self.entry(from), self.entry(to)) else {
            return Err(no_path);
        };
        let octile = |&(c, r): &Cell| {
            let (dx, dy) = (c.abs_diff(goal.0), r.abs_diff(goal.1));
            STRAIGHT * dx.max(dy) + (DIAGONAL - STRAIGHT) * dx.min(dy)
        };
        let (cells, _) =
            astar(&start, |c| self.successors(c), octile, |c| *c == goal).ok_or(no_path)?;
        let mut waypoints = vec![from];
        waypoints.extend(cells.iter().map(|&c| self.centre(c)));
        waypoints.push(to);
        Ok(self.smooth(&waypoints))
    }

    /// The free grid cell centre nearest to `p` (ties by row, then column), if any: where a
    /// robot whose pose the world moved into (an object rolled against it) backs off to.
    pub fn nearest_free(&self, p: [f32; 2]) -> Option<[f32; 2]> {
        let mut best: Option<(f32, [f32; 2])> = None;
        for r in 0..self.rows {
            for c in 0..self.cols {
                if self.cell_free((c, r)) {
                    let q = self.centre((c, r));
                    let d = dist(p, q);
                    if best.is_none_or(|(bd, _)| d < bd) {
                        best = Some((d, q));
                    }
                }
            }
        }
        best.map(|(_, q)| q)
    }

    /// A collision-free path from `from` to the nearest (by path length) free pose within
    /// `reach` of `target`: how the robot gets close enough to pick or drop something. Stays put
    /// when `from` is already within reach. Deterministic.
    #[expect(
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss,
        clippy::cast_precision_loss,
        reason = "the heuristic is a non-negative distance in tenths of a cell"
    )]
    pub fn plan_to_reach(
        &self,
        from: [f32; 2],
        target: [f32; 2],
        reach: f32,
    ) -> Result<Vec<[f32; 2]>, PlanError> {
        if !self.is_free(from) {
            return Err(PlanError::StartBlocked(from));
        }
        if dist(from, target) <= reach {
            return Ok(vec![from]);
        }
        let unreachable = PlanError::Unreachable {
            from,
            target,
            reach,
        };
        let Some(start) = self.entry(from) else {
            return Err(unreachable);
        };
        // Admissible: the Euclidean distance still to cover (in the cost unit, a tenth of a
        // cell) never exceeds the octile cost of covering it.
        let scale = STRAIGHT as f32 / self.cell;
        let heuristic =
            |&c: &Cell| ((dist(self.centre(c), target) - reach).max(0.0) * scale).floor() as u32;
        let (cells, _) = astar(
            &start,
            |c| self.successors(c),
            heuristic,
            |&c| dist(self.centre(c), target) <= reach,
        )
        .ok_or(unreachable)?;
        let mut waypoints = vec![from];
        waypoints.extend(cells.iter().map(|&c| self.centre(c)));
        Ok(self.smooth(&waypoints))
    }

    /// Where the exact pose `p` joins the grid: its own cell or, when that is not free (a pose
    /// near an obstacle can be free while its cell is not), the nearest free cell within two
    /// cells that a free segment from `p` reaches.
    fn entry(&self, p: [f32; 2]) -> Option<Cell> {
        let (c0, r0) = self.cell_of(p);
        let mut candidates: Vec<(f32, Cell)> = (-2..=2)
            .flat_map(|dr| (-2..=2).map(move |dc| (c0 + dc, r0 + dr)))
            .filter(|&c| self.cell_free(c))
            .map(|c| (dist(p, self.centre(c)), c))
            .collect();
        candidates.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        candidates
            .into_iter()
            .find(|&(_, c)| self.segment_free(p, self.centre(c)))
            .map(|(_, c)| c)
    }

    /// Greedy line-of-sight shortcutting: from each kept waypoint, jump to the farthest later
    /// one that a free segment reaches.
    fn smooth(&self, waypoints: &[[f32; 2]]) -> Vec<[f32; 2]> {
        let mut out = vec![waypoints[0]];
        let mut i = 0;
        while i + 1 < waypoints.len() {
            let mut j = waypoints.len() - 1;
            while j > i + 1 && !self.segment_free(waypoints[i], waypoints[j]) {
                j -= 1;
            }
            out.push(waypoints[j]);
            i = j;
        }
        out
    }
}

/// The length of a path.
pub fn path_length(path: &[[f32; 2]]) -> f32 {
    path.windows(2).map(|w| dist(w[0], w[1])).sum()
}

/// Panics unless the robot's footprint along `path` (every millimetre) overlaps no obstacle of
/// `planner` and stays on its floor: the planner tests' check, and the counting robot's.
#[cfg(test)]
#[expect(
    clippy::cast_possible_truncation,
    clippy::cast_sign_loss,
    clippy::cast_precision_loss,
    reason = "a few thousand samples"
)]
pub(crate) fn assert_footprint_free(planner: &Planner, path: &[[f32; 2]]) {
    for w in path.windows(2) {
        let n = (dist(w[0], w[1]) / 0.001).ceil() as usize;
        for i in 0..=n {
            let t = i as f32 / n.max(1) as f32;
            let q = [
                w[0][0] + t * (w[1][0] - w[0][0]),
                w[0][1] + t * (w[1][1] - w[0][1]),
            ];
            assert!(planner.clearance(q) >= -1e-5, "{q:?} collides on {path:?}");
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    const FLOOR: ([f32; 2], [f32; 2]) = ([-2.0, -2.0], [2.0, 2.0]);
    const ROBOT: f32 = 0.25;

    /// Sixteen discs of radius 0.2 on a circle of radius 0.8 about `centre`: no way in.
    fn ring_around(centre: [f32; 2]) -> Vec<Disc> {
        (0..16u8)
            .map(|k| {
                let a = f32::from(k) / 16.0 * std::f32::consts::TAU;
                Disc {
                    center: [centre[0] + 0.8 * a.cos(), centre[1] + 0.8 * a.sin()],
                    radius: 0.2,
                }
            })
            .collect()
    }

    fn planner(obstacles: Vec<Disc>) -> Planner {
        Planner::new(FLOOR.0, FLOOR.1, ROBOT, obstacles, 0.05)
    }

    #[test]
    fn the_rasterized_grid_equals_testing_every_cell() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..10 {
            let obstacles: Vec<Disc> = (0..12)
                .map(|_| Disc {
                    center: [rng.random_range(-2.2..2.2), rng.random_range(-2.2..2.2)],
                    radius: rng.random_range(0.02..0.3),
                })
                .collect();
            let boxes = vec![Aabb {
                min: [rng.random_range(-1.5..0.0), rng.random_range(-1.5..0.0)],
                max: [rng.random_range(0.1..1.5), rng.random_range(0.1..1.5)],
            }];
            let p = Planner::with_boxes(FLOOR.0, FLOOR.1, ROBOT, obstacles, boxes, 0.04);
            let half_diagonal = 0.04 * std::f32::consts::FRAC_1_SQRT_2;
            for row in 0..p.rows {
                for col in 0..p.cols {
                    let brute = p.clearance(p.centre((col, row))) >= half_diagonal;
                    assert_eq!(p.cell_free((col, row)), brute, "cell ({col}, {row})");
                }
            }
        }
    }

    #[test]
    fn an_empty_floor_gives_a_straight_line() {
        let p = planner(Vec::new());
        let path = p.plan([-1.5, -1.5], [1.5, 1.0]).unwrap();
        assert_eq!(path, [[-1.5, -1.5], [1.5, 1.0]]);
    }

    #[test]
    fn the_path_goes_around_an_obstacle() {
        let wall = Disc {
            center: [0.0, 0.0],
            radius: 0.6,
        };
        let p = planner(vec![wall]);
        let (from, to) = ([-1.5, 0.0], [1.5, 0.0]);
        let path = p.plan(from, to).unwrap();
        assert!(path.len() >= 3, "{path:?}");
        assert_eq!((path[0], *path.last().unwrap()), (from, to));
        assert_footprint_free(&p, &path);
        // Around a disc of radius 0.85 (inflated), not much longer than the arc (about 3.6 m).
        let length = path_length(&path);
        assert!(length > 3.0 && length < 4.2, "{length}");
    }

    #[test]
    fn blocked_goals_and_enclosed_goals_are_reported() {
        let p = planner(vec![Disc {
            center: [1.0, 1.0],
            radius: 0.3,
        }]);
        assert_eq!(
            p.plan([-1.0, -1.0], [1.1, 1.0]),
            Err(PlanError::GoalBlocked([1.1, 1.0]))
        );
        assert_eq!(
            p.plan([-1.9, 0.0], [1.0, 0.0]),
            Err(PlanError::StartBlocked([-1.9, 0.0]))
        );
        // A ring of discs around the goal.
        let p = planner(ring_around([1.0, 0.0]));
        assert!(matches!(
            p.plan([-1.5, 0.0], [1.0, 0.0]),
            Err(PlanError::NoPath { .. })
        ));
    }

    #[test]
    fn random_worlds_give_free_paths_or_a_reason() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (mut planned, mut refused, mut detours) = (0, 0, 0);
        for _ in 0..40 {
            // Like the counting task: objects of 8-24 cm across in a 3.2 m square.
            let obstacles: Vec<Disc> = (0..10)
                .map(|_| Disc {
                    center: [rng.random_range(-1.6..1.6), rng.random_range(-1.6..1.6)],
                    radius: rng.random_range(0.04..0.12),
                })
                .collect();
            let p = planner(obstacles);
            // Free start and goal poses, as the harness asks for.
            let mut free_pose = || loop {
                let q = [rng.random_range(-1.7..1.7), rng.random_range(-1.7..1.7)];
                if p.is_free(q) {
                    break q;
                }
            };
            let (from, to) = (free_pose(), free_pose());
            match p.plan(from, to) {
                Ok(path) => {
                    assert_eq!((path[0], *path.last().unwrap()), (from, to));
                    assert_footprint_free(&p, &path);
                    assert_eq!(p.plan(from, to).unwrap(), path, "deterministic");
                    planned += 1;
                    detours += usize::from(path.len() > 2);
                }
                Err(PlanError::StartBlocked(_) | PlanError::GoalBlocked(_)) => refused += 1,
                Err(PlanError::NoPath { .. }) => {
                    assert!(p.is_free(from) && p.is_free(to));
                    refused += 1;
                }
                Err(e @ PlanError::Unreachable { .. }) => panic!("plan() said {e}"),
            }
        }
        assert!(
            planned >= 30 && detours >= 5,
            "{planned} planned ({detours} around obstacles), {refused} refused"
        );
    }

    #[test]
    fn reaching_a_target_stops_within_reach_and_goes_around_boxes() {
        // A tray between the robot and an object behind it: the robot may not cross the tray.
        let tray = Aabb {
            min: [-0.4, -0.6],
            max: [0.4, 0.6],
        };
        let object = Disc {
            center: [1.0, 0.0],
            radius: 0.08,
        };
        let p = Planner::with_boxes(FLOOR.0, FLOOR.1, ROBOT, vec![object], vec![tray], 0.05);
        let from = [-1.2, 0.0];
        let path = p.plan_to_reach(from, object.center, 0.6).unwrap();
        let end = *path.last().unwrap();
        assert!(dist(end, object.center) <= 0.6, "{path:?}");
        assert_footprint_free(&p, &path);
        // Around the tray: longer than the straight line to the reach circle (1.6 m).
        assert!(path_length(&path) > 1.7, "{path:?}");
        // Already within reach: stay.
        assert_eq!(p.plan_to_reach(end, object.center, 0.6).unwrap(), [end]);
        // The box is not a free pose, and a target inside a ring is unreachable.
        assert!(!p.is_free([0.0, 0.0]));
        let p = planner(ring_around([1.0, 0.0]));
        assert!(matches!(
            p.plan_to_reach([-1.5, 0.0], [1.0, 0.0], 0.3),
            Err(PlanError::Unreachable { .. })
        ));
    }
}
