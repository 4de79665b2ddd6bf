//! What the navigation experiment reports: per goal, per cost source, and the HTML table.

use std::collections::BTreeMap;

use serde::Serialize;

use super::NavConfig;
use super::routes::{GoalKind, LegRoutes};

/// Why a goal failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Failure {
    /// Not reached within the per-goal timeout.
    Timeout,
    /// Not moving: less than `stuck_distance_m` driven within the stuck window.
    Stuck,
    /// Moving without getting closer: the best distance from the goal did not shrink within
    /// the progress window.
    NoProgress,
    /// Replans in a row found no way towards the goal.
    NoPath,
}

/// What the navigation grid held where the robot collided, when it collided: why the planner
/// let it drive there.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Belief {
    /// Never seen (planned through at `nav.unknown_cost`).
    Unknown,
    /// Lethal or inscribed: the planner knew, and the robot drove there all the same (its
    /// footprint beyond the inscribed disc, the escape radius, or the path follower's
    /// tracking).
    Lethal,
    /// Near an earlier collision point ([`crate::nav::NavConfig::bump_memory`]).
    Bumped,
    /// A finite cost: the cost source rated it traversable.
    Traversable,
}

impl Belief {
    /// The name in reports.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Unknown => "unknown",
            Self::Lethal => "lethal",
            Self::Bumped => "bumped",
            Self::Traversable => "traversable",
        }
    }
}

/// One collision (a rising edge of the collision flag): what stopped the robot and what the
/// planner believed there.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CollisionEvent {
    /// Sim time since the goal started, seconds.
    pub time_s: f64,
    /// The collision box's centre (world x, y, the robot's pose estimate), metres.
    pub at: [f64; 2],
    /// What stopped the robot: the first contact's object kind (`trunk`, `bush`, …, from the
    /// simulator's ground truth), or `slope`.
    pub hit: String,
    /// The contact is a rigid (opaque) object, not a dense permeable medium (an NTR bush or
    /// hedge) or a slope.
    pub rigid: bool,
    /// The navigation grid at [`at`](Self::at) just before the collision.
    pub belief: Belief,
    /// The grid's cost there when [`Belief::Traversable`], cost units.
    pub cost: Option<f32>,
}

/// One goal of one cost source.
#[derive(Clone, Debug, Serialize)]
pub struct GoalRow {
    /// Goal number (from 0).
    pub goal: usize,
    /// Goal position (world x, y), metres.
    pub target: [f64; 2],
    /// Straight-line distance from where the robot started this goal, metres.
    pub straight_m: f64,
    /// The ground truth's class of the leg from the previous goal (the start first) to this
    /// one (`None` when the experiment was not given the scene's routes).
    pub kind: Option<GoalKind>,
    /// Reached within the tolerance.
    pub success: bool,
    /// Sim time spent on this goal, seconds.
    pub time_s: f64,
    /// Distance driven (true), metres.
    pub distance_m: f64,
    /// Distance from the goal at the end, metres.
    pub final_distance_m: f64,
    /// Collisions (rising edges of the collision flag).
    pub collisions: usize,
    /// Collisions with rigid (opaque) objects ([`CollisionEvent::rigid`]).
    pub rigid_collisions: usize,
    /// Steps with the collision flag set.
    pub collision_steps: usize,
    /// Sim time the simulator refused the robot's motion (pushing against an obstacle, or the
    /// body's side or rear against one while turning), seconds.
    pub blocked_s: f64,
    /// Replans.
    pub replans: usize,
    /// Recovery manoeuvres (backing off or creeping forward).
    pub recoveries: usize,
    /// Why it failed, if it did.
    pub failure: Option<Failure>,
    /// Wall time, seconds.
    pub wall_s: f64,
    /// Every collision, in order.
    pub collision_events: Vec<CollisionEvent>,
}

/// Totals of one cost source over its goals.
#[derive(Clone, Debug, Default, Serialize)]
pub struct NavTotals {
    /// Goals attempted.
    pub goals: usize,
    /// Goals reached.
    pub reached: usize,
    /// Sim time, seconds.
    pub time_s: f64,
    /// Distance driven, metres.
    pub distance_m: f64,
    /// Collisions.
    pub collisions: usize,
    /// Collisions with rigid (opaque) objects.
    pub rigid_collisions: usize,
    /// Wall time (mapping, costmaps, planning and the simulator), seconds.
    pub wall_s: f64,
    /// Wall time of the p(TR) estimates (model inference or the geometric rule), seconds.
    pub estimate_s: f64,
    /// Goals and successes by the ground truth's class of their leg (`vegetation_blocked`,
    /// `open`, `unreachable`; empty when the goals were not classified).
    pub by_kind: BTreeMap<String, KindTotals>,
}

/// Goals of one class and what came of them.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct KindTotals {
    /// Goals attempted.
    pub goals: usize,
    /// Goals reached.
    pub reached: usize,
    /// Collisions.
    pub collisions: usize,
    /// Collisions with rigid (opaque) objects.
    pub rigid_collisions: usize,
}

impl NavTotals {
    /// Fills [`NavTotals::by_kind`] from the rows' kinds.
    pub fn tally_kinds(&mut self, rows: &[GoalRow]) {
        self.by_kind.clear();
        for r in rows {
            if let Some(k) = r.kind {
                let t = self.by_kind.entry(k.name().to_string()).or_default();
                t.goals += 1;
                t.reached += usize::from(r.success);
                t.collisions += r.collisions;
                t.rigid_collisions += r.rigid_collisions;
            }
        }
    }
}

/// The run of one cost source.
#[derive(Clone, Debug, Serialize)]
pub struct SourceRun {
    /// `learned` or `geometric`.
    pub source: String,
    /// Per goal.
    pub goals: Vec<GoalRow>,
    /// Totals.
    pub totals: NavTotals,
}

/// The navigation experiment: the same goals for every cost source.
#[derive(Clone, Debug, Serialize)]
pub struct NavReport {
    /// Robot start (world x, y), metres.
    pub start: [f64; 2],
    /// The goals, in order.
    pub goals: Vec<[f64; 2]>,
    /// The ground truth's routes of each leg (from the previous goal, the start first), in
    /// goal order.
    pub legs: Vec<LegRoutes>,
    /// One run per cost source.
    pub sources: Vec<SourceRun>,
    /// The configuration.
    pub config: NavConfig,
}

/// What `run` did about navigation, for `report.json` (`navigation`).
#[derive(Clone, Debug, Serialize)]
#[serde(untagged)]
pub enum Navigation {
    /// The experiment ran.
    Done(Box<NavReport>),
    /// It did not, and why.
    Skipped {
        /// The reason (e.g. a recording has no simulator to drive).
        skipped: String,
    },
}

impl Failure {
    /// The name in `report.json`.
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Timeout => "timeout",
            Self::Stuck => "stuck",
            Self::NoProgress => "no_progress",
            Self::NoPath => "no_path",
        }
    }
}

impl Navigation {
    /// A small HTML section: per cost source and goal, success, time, distance, collisions
    /// (the paper's Table VII), and the totals.
    pub fn html(&self) -> String {
        use std::fmt::Write;
        let mut h =
            String::from("<h3>Point-to-point navigation (learned vs geometric costmap)</h3>");
        let report = match self {
            Self::Skipped { skipped } => {
                let text = skipped
                    .replace('&', "&amp;")
                    .replace('<', "&lt;")
                    .replace('>', "&gt;");
                let _ = write!(h, "<p>Skipped: {text}</p>");
                return h;
            }
            Self::Done(r) => r,
        };
        let _ = write!(
            h,
            "<p>Start ({:.1}, {:.1}) m; goals: {}.</p>",
            report.start[0],
            report.start[1],
            report
                .goals
                .iter()
                .map(|g| format!("({:.1}, {:.1})", g[0], g[1]))
                .collect::<Vec<_>>()
                .join(", ")
        );
        h.push_str(
            "<table><tr><th>costmap</th><th>goal</th><th>kind</th><th>straight (m)</th><th>success</th>\
             <th>time (s)</th><th>distance (m)</th><th>collisions (rigid)</th><th>replans</th>\
             <th>failure</th></tr>",
        );
        for s in &report.sources {
            for g in &s.goals {
                let _ = write!(
                    h,
                    "<tr><td>{}</td><td>{}</td><td>{}</td><td>{:.1}</td><td>{}</td><td>{:.1}</td><td>{:.1}</td><td>{} ({})</td><td>{}</td><td>{}</td></tr>",
                    s.source,
                    g.goal,
                    g.kind.map_or("", |k| k.name()),
                    g.straight_m,
                    if g.success { "yes" } else { "no" },
                    g.time_s,
                    g.distance_m,
                    g.collisions,
                    g.rigid_collisions,
                    g.replans,
                    g.failure.map_or("", |f| f.as_str()),
                );
            }
            let t = &s.totals;
            let _ = write!(
                h,
                "<tr><th>{}</th><th>all</th><th>{}</th><th></th><th>{}/{}</th><th>{:.1}</th><th>{:.1}</th><th>{} ({})</th><th></th><th>{:.0} s wall</th></tr>",
                s.source,
                t.by_kind
                    .iter()
                    .map(|(k, v)| format!("{k} {}/{}", v.reached, v.goals))
                    .collect::<Vec<_>>()
                    .join(", "),
                t.reached,
                t.goals,
                t.time_s,
                t.distance_m,
                t.collisions,
                t.rigid_collisions,
                t.wall_s
            );
        }
        h.push_str("</table>");
        h
    }
}
