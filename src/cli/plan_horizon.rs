//! `permap plan --horizon H` above 1: the horizon planner's options and its run (MODEL.md "The
//! horizon planner").

use anyhow::{Result, bail};
use clap::Args;
use permap::planner::tree::{self, DeeperViews, DiscViews, HorizonOptions, Rollout, Search};
use permap::planner::{HorizonPlan, PlanOptions};
use permap::scene::{Scene, Viewpoint};
use permap::{Evaluator, Task};

/// The horizon planner's options of `permap plan`.
#[derive(Args, Debug, Clone)]
pub struct HorizonArgs {
    /// How many views ahead to plan (1: the paper's next best view, whatever --planner says).
    #[arg(long, default_value_t = tree::DEFAULT_HORIZON)]
    pub horizon: usize,
    /// How the sequences are searched: greedy (the best view at every step) or mcts (UCT).
    #[arg(long, value_enum, default_value_t = Search::Greedy)]
    pub planner: Search,
    /// The discount of a later view's reward (in [0, 1]).
    #[arg(long, default_value_t = tree::DEFAULT_DISCOUNT)]
    pub discount: f64,
    /// The travel cost λ: nats of reward per metre of path.
    #[arg(long, default_value_t = tree::DEFAULT_TRAVEL_COST)]
    pub travel_cost: f64,
    /// MCTS iterations.
    #[arg(long, default_value_t = tree::DEFAULT_ITERATIONS)]
    pub iterations: usize,
    /// UCT's exploration constant, in units of the root's largest one-step reward.
    #[arg(long, default_value_t = tree::DEFAULT_EXPLORATION)]
    pub exploration: f64,
    /// How an MCTS rollout picks a view: greedy (the largest reward) or random (seeded).
    #[arg(long, value_enum, default_value_t = Rollout::Greedy)]
    pub rollout: Rollout,
}

impl HorizonArgs {
    /// The options, checked: a one-line error naming the option.
    pub fn options(&self, seed: u64) -> Result<HorizonOptions> {
        let o = HorizonOptions {
            horizon: self.horizon,
            search: self.planner,
            discount: self.discount,
            travel_cost: self.travel_cost,
            iterations: self.iterations,
            exploration: self.exploration,
            rollout: self.rollout,
            seed,
        };
        if let Err(permap::PermapError::InvalidRequest(m)) = o.check() {
            // The library's message starts with the option's name; the command line's has dashes.
            let (name, rest) = m.split_once(' ').unwrap_or((&m, ""));
            bail!("--{} {rest}", name.replace('_', "-"));
        }
        Ok(o)
    }
}

/// Plans `args.horizon` views ahead from `pose` among sampled views and prints the sequence.
pub fn run(
    ev: &mut Evaluator,
    scene: &Scene,
    pose: &Viewpoint,
    plan: &PlanOptions,
    options: &HorizonOptions,
    deeper: DeeperViews,
    task: Task,
) -> Result<HorizonPlan> {
    let source = DiscViews { options: *plan, deeper };
    let start = std::time::Instant::now();
    let p = tree::plan_horizon(ev, scene, pose, &source, options, task)?;
    let elapsed = start.elapsed().as_secs_f64();
    println!("backend: {}", p.backend);
    println!(
        "{} plan of horizon {}: {} views evaluated in {} requests, {} nodes, {:.3} s; return {:.4}",
        options.search.name(),
        options.horizon,
        p.views_evaluated,
        p.requests,
        p.nodes,
        elapsed,
        p.value
    );
    for (i, s) in p.steps.iter().enumerate() {
        println!(
            "  view {}: #{} at {}, gain {:.4}, path {:.3} m, reward {:.4}",
            i + 1,
            s.index,
            crate::cli::common::describe_view(&s.reach.view, scene.dims),
            s.gains.iter().sum::<f64>(),
            s.reach.length,
            s.reward
        );
    }
    Ok(p)
}
