//! The horizon planner's settings (MODEL.md "The horizon planner"): the horizon, the search
//! (`greedy` or `mcts`), the discount, the travel cost `λ`, and MCTS's iterations, exploration
//! constant and rollout policy, with their defaults and the checks that name a bad one.

use std::fmt;
use std::str::FromStr;

use crate::error::{PermapError, Result};

/// The horizon of `permap plan` unless told: one view, the paper's planner.
pub const DEFAULT_HORIZON: usize = 1;
/// The longest horizon accepted: beyond it the discounted rewards are below `0.9^64 ≈ 0.001` of the
/// first step's and the expected beliefs have long stopped resembling what the robot will see.
pub const MAX_HORIZON: usize = 64;
/// `γ`: a view one step later counts 0.9 of one now. The robot replans after every view (receding
/// horizon), so later views of a plan are less likely to be carried out as planned.
pub const DEFAULT_DISCOUNT: f64 = 0.9;
/// `λ` in nats per metre: a 2 m move (the paper's budget) costs 0.1 nats, about a tenth of a fresh
/// target's gain with the default sensor at 3 m, so the travel cost breaks near-ties in favour of
/// the shorter move without keeping the robot from crossing a room for a target.
pub const DEFAULT_TRAVEL_COST: f64 = 0.05;
/// MCTS iterations unless told: at most `H − 1` node expansions each (BENCHMARKS.md: about 0.3 s
/// for horizon 3 on the office map on the fast CPU path).
pub const DEFAULT_ITERATIONS: usize = 200;
/// UCT's exploration constant `c`, in units of the root's largest one-step reward (so that it
/// does not depend on the scale of the gains).
pub const DEFAULT_EXPLORATION: f64 = 1.0;

/// How the tree is searched.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum Search {
    /// At every depth the view with the largest utility (horizon 1: the paper's planner).
    #[default]
    Greedy,
    /// Monte Carlo tree search with UCT.
    Mcts,
}

/// How an MCTS rollout chooses among a node's children.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum Rollout {
    /// The child with the largest reward.
    #[default]
    Greedy,
    /// A child drawn uniformly (seeded).
    Random,
}

/// Where the views of a node below the root come from (the root's are always drawn over the
/// geodesic field of the pose: MODEL.md "The horizon planner").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum DeeperViews {
    /// Over the geodesic field of the node's own pose (every reachable view, its path bent around
    /// walls where it must be): the tree whose plans docs/experiments.md measures.
    #[default]
    Geodesic,
    /// Among the views a straight collision-free move within the budget reaches (no field per
    /// node: several times cheaper; views around a corner are offered at the root only).
    Straight,
}

impl DeeperViews {
    pub const ALL: [DeeperViews; 2] = [DeeperViews::Geodesic, DeeperViews::Straight];
    /// The name the command line, the JSON outputs and [`FromStr`] use: `geodesic` or `straight`.
    pub fn name(self) -> &'static str {
        match self {
            DeeperViews::Geodesic => "geodesic",
            DeeperViews::Straight => "straight",
        }
    }
}

impl Search {
    pub const ALL: [Search; 2] = [Search::Greedy, Search::Mcts];
    /// The name the command line, the JSON outputs and [`FromStr`] use: `greedy` or `mcts`.
    pub fn name(self) -> &'static str {
        match self {
            Search::Greedy => "greedy",
            Search::Mcts => "mcts",
        }
    }
}

impl Rollout {
    pub const ALL: [Rollout; 2] = [Rollout::Greedy, Rollout::Random];
    /// The name the command line, the JSON outputs and [`FromStr`] use: `greedy` or `random`.
    pub fn name(self) -> &'static str {
        match self {
            Rollout::Greedy => "greedy",
            Rollout::Random => "random",
        }
    }
}

impl fmt::Display for Search {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Search {
    type Err = PermapError;
    fn from_str(s: &str) -> Result<Search> {
        crate::vocab::parse_named(&Search::ALL, Search::name, s, "planner")
    }
}

impl FromStr for Rollout {
    type Err = PermapError;
    fn from_str(s: &str) -> Result<Rollout> {
        crate::vocab::parse_named(&Rollout::ALL, Rollout::name, s, "rollout")
    }
}

/// The search's settings (defaults: the constants above).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HorizonOptions {
    /// `H`, the number of views a sequence holds.
    pub horizon: usize,
    pub search: Search,
    /// `γ ∈ [0, 1]`.
    pub discount: f64,
    /// `λ ≥ 0`, nats per metre of path.
    pub travel_cost: f64,
    /// MCTS iterations (at least 1).
    pub iterations: usize,
    /// UCT's `c ≥ 0`.
    pub exploration: f64,
    pub rollout: Rollout,
    /// The seed of the random rollouts (the views' seeds belong to the [`ViewSource`]).
    pub seed: u64,
}

impl Default for HorizonOptions {
    fn default() -> Self {
        HorizonOptions {
            horizon: DEFAULT_HORIZON,
            search: Search::Greedy,
            discount: DEFAULT_DISCOUNT,
            travel_cost: DEFAULT_TRAVEL_COST,
            iterations: DEFAULT_ITERATIONS,
            exploration: DEFAULT_EXPLORATION,
            rollout: Rollout::Greedy,
            seed: 0,
        }
    }
}

impl HorizonOptions {
    /// Refuses settings that cannot run: an `InvalidRequest` whose message starts with the
    /// option's name (`horizon`, `discount`, `travel_cost`, `iterations`, `exploration`).
    pub fn check(&self) -> Result<()> {
        let bad = |m: String| Err(PermapError::InvalidRequest(m));
        if self.horizon == 0 {
            return bad("horizon 0: a plan holds at least one view (1 is the paper's planner)".into());
        }
        if self.horizon > MAX_HORIZON {
            return bad(format!("horizon {}: at most {MAX_HORIZON} views ahead", self.horizon));
        }
        if !(self.discount.is_finite() && (0.0..=1.0).contains(&self.discount)) {
            return bad(format!("discount {}: not in [0, 1]", self.discount));
        }
        if !(self.travel_cost.is_finite() && self.travel_cost >= 0.0) {
            return bad(format!("travel_cost {}: not a finite cost >= 0 (nats per metre)", self.travel_cost));
        }
        if self.search == Search::Mcts && self.iterations == 0 {
            return bad("iterations 0: the MCTS planner needs at least one iteration".into());
        }
        if !(self.exploration.is_finite() && self.exploration >= 0.0) {
            return bad(format!("exploration {}: not a finite constant >= 0", self.exploration));
        }
        Ok(())
    }

    /// The settings as the JSON outputs name them.
    pub fn to_json(&self) -> serde_json::Value {
        let mut j = serde_json::json!({
            "planner": self.search.name(), "horizon": self.horizon, "discount": self.discount, "travel_cost": self.travel_cost,
        });
        if self.search == Search::Mcts {
            j["iterations"] = self.iterations.into();
            j["exploration"] = self.exploration.into();
            j["rollout"] = self.rollout.name().into();
            j["seed"] = self.seed.into();
        }
        j
    }
}
