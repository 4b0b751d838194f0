//! Monte Carlo tree search with UCT over the horizon planner's tree ([`crate::planner::tree`]).
//!
//! An iteration descends from the root: at an expanded node it takes, among the children with a
//! finite reward, an unvisited one first (the largest reward first, ties: the lowest index) and
//! otherwise the one with the largest `Q + c·s·√(ln N / n)` (`Q` the child's mean return, `n` its
//! visits, `N` the node's, `s` the root's largest one-step reward, so that `c` does not depend on
//! the gains' scale). At an unvisited child it rolls out to the horizon ([`Rollout`]: the child
//! with the largest reward or a seeded uniform one, each rollout node expanded and kept in the
//! tree) and backs the return `r + γ·G` up the path. Every expansion is one evaluator request for
//! all of a node's children. The first iterations, one per root child, are batched
//! ([`first_visits`]: their choices do not depend on each other), a level of their rollouts in one
//! evaluator request; the rest of the loop is sequential, so the tree, and the plan, do not depend
//! on the thread count.
//!
//! The plan: from the root, the visited child with the largest mean return (ties: the lowest
//! index), then the same below it; where none of a node's children was visited, the one with the
//! largest reward (expanding the nodes a rollout did not reach, so that the plan has `H` views).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::Result;
use crate::planner::horizon_options::Rollout;
use crate::planner::search_tree::{Child, Tree};

/// Runs `tree.options.iterations` iterations from the expanded root and returns the chosen
/// `(node, child)` pairs, root first (empty when the root has no child with a finite reward).
pub(crate) fn search(tree: &mut Tree<'_>) -> Result<Vec<(usize, usize)>> {
    let horizon = tree.options.horizon;
    let scale = tree.children(0).iter().map(|c| c.reward.abs()).filter(|r| r.is_finite()).fold(0.0, f64::max);
    let scale = if scale > 0.0 { scale } else { 1.0 };
    let exploration = tree.options.exploration * scale;
    let mut rng = ChaCha8Rng::seed_from_u64(tree.options.seed);
    let first = first_visits(tree, &mut rng)?;
    for _ in first..tree.options.iterations {
        let mut path: Vec<(usize, usize)> = Vec::new();
        let mut id = 0;
        let mut tail = 0.0;
        loop {
            tree.expand(id)?;
            let Some(c) = select(tree, id, exploration) else { break };
            path.push((id, c));
            if tree.children(id)[c].visits == 0 {
                tail = rollout(tree, id, c, &mut rng)?;
                break;
            }
            if tree.nodes[id].depth + 1 >= horizon {
                break;
            }
            id = tree.child_node(id, c);
        }
        if path.is_empty() {
            break;
        }
        let mut g = tail;
        for &(id, c) in path.iter().rev() {
            let discount = tree.options.discount;
            let node = &mut tree.nodes[id];
            node.visits += 1;
            let child = &mut node.children.as_mut().expect("expanded")[c];
            g = child.reward + discount * g;
            child.visits += 1;
            child.total += g;
        }
    }
    chosen(tree)
}

/// The first iterations, batched: until every root child with a finite reward is visited once,
/// UCT takes the unvisited one with the largest reward (ties: the lowest index), which does not
/// depend on the other iterations' returns, so those iterations' rollouts run side by side, one
/// level at a time, each level's nodes expanded in one evaluator request
/// ([`Tree::expand_many`]). A random rollout draws level by level in the order of the
/// iterations. Returns how many iterations it ran.
fn first_visits(tree: &mut Tree<'_>, rng: &mut ChaCha8Rng) -> Result<usize> {
    let horizon = tree.options.horizon;
    let discount = tree.options.discount;
    let children = tree.children(0);
    let mut order: Vec<usize> = (0..children.len()).filter(|&c| children[c].reward.is_finite()).collect();
    order.sort_by(|&a, &b| children[b].reward.total_cmp(&children[a].reward).then(a.cmp(&b)));
    order.truncate(tree.options.iterations);
    // Each rollout's current (node, child) and its rewards after the root child.
    let mut at: Vec<Option<(usize, usize)>> = order.iter().map(|&c| Some((0, c))).collect();
    let mut rewards: Vec<Vec<f64>> = vec![Vec::new(); order.len()];
    for _depth in 1..horizon {
        let live: Vec<usize> = (0..at.len()).filter(|&r| at[r].is_some()).collect();
        if live.is_empty() {
            break;
        }
        let pairs: Vec<(usize, usize)> = live.iter().map(|&r| at[r].expect("live")).collect();
        let next = tree.child_nodes(&pairs);
        tree.expand_many(&next)?;
        for (&r, &n) in live.iter().zip(&next) {
            at[r] = pick(tree, n, rng).map(|p| {
                rewards[r].push(tree.children(n)[p].reward);
                (n, p)
            });
        }
    }
    for (r, &c) in order.iter().enumerate() {
        let tail = rewards[r].iter().rev().fold(0.0, |g, x| x + discount * g);
        let node = &mut tree.nodes[0];
        node.visits += 1;
        let child = &mut node.children.as_mut().expect("expanded")[c];
        child.visits += 1;
        child.total += child.reward + discount * tail;
    }
    Ok(order.len())
}

/// The child a rollout takes at the expanded node `n` ([`Rollout`]), if any has a finite reward.
fn pick(tree: &Tree<'_>, n: usize, rng: &mut ChaCha8Rng) -> Option<usize> {
    match tree.options.rollout {
        Rollout::Greedy => tree.best_by_reward(n),
        Rollout::Random => {
            let finite: Vec<usize> =
                tree.children(n).iter().enumerate().filter(|(_, ch)| ch.reward.is_finite()).map(|(i, _)| i).collect();
            (!finite.is_empty()).then(|| finite[rng.random_range(0..finite.len())])
        }
    }
}

/// The child UCT picks at node `id` (see the module doc), if any has a finite reward.
fn select(tree: &Tree<'_>, id: usize, exploration: f64) -> Option<usize> {
    let children = tree.children(id);
    let finite = |c: &&Child| c.reward.is_finite();
    let mut best: Option<(bool, f64, usize)> = None;
    let ln_n = (tree.nodes[id].visits.max(1) as f64).ln();
    for (i, c) in children.iter().enumerate() {
        if !finite(&c) {
            continue;
        }
        let unvisited = c.visits == 0;
        let score = if unvisited { c.reward } else { c.mean() + exploration * (ln_n / c.visits as f64).sqrt() };
        let better = match best {
            None => true,
            Some((b_unvisited, b_score, _)) => (unvisited && !b_unvisited) || (unvisited == b_unvisited && score > b_score),
        };
        if better {
            best = Some((unvisited, score, i));
        }
    }
    best.map(|(_, _, i)| i)
}

/// The discounted return after child `c` of node `id`: its node's rollout to the horizon.
fn rollout(tree: &mut Tree<'_>, id: usize, c: usize, rng: &mut ChaCha8Rng) -> Result<f64> {
    let horizon = tree.options.horizon;
    let mut rewards = Vec::new();
    let (mut id, mut c) = (id, c);
    while tree.nodes[id].depth + 1 < horizon {
        let next = tree.child_node(id, c);
        tree.expand(next)?;
        let Some(p) = pick(tree, next, rng) else { break };
        rewards.push(tree.children(next)[p].reward);
        (id, c) = (next, p);
    }
    let discount = tree.options.discount;
    Ok(rewards.iter().rev().fold(0.0, |g, r| r + discount * g))
}

/// The plan the statistics point to (see the module doc), to the horizon: below a node none of
/// whose children was visited, the sequence goes on by the largest reward, making and expanding
/// the nodes a rollout did not (a random rollout may have gone another way), so that the plan has
/// `H` views wherever the tree has them.
fn chosen(tree: &mut Tree<'_>) -> Result<Vec<(usize, usize)>> {
    let mut out = Vec::new();
    let mut id = 0;
    loop {
        let Some(children) = tree.nodes[id].children.as_deref() else { break };
        let visited: Vec<f64> =
            children.iter().map(|c| if c.visits > 0 && c.reward.is_finite() { c.mean() } else { f64::NAN }).collect();
        let pick = match crate::vocab::argmax(&visited) {
            Some(b) => Some(b.index),
            None => tree.best_by_reward(id),
        };
        let Some(c) = pick else { break };
        out.push((id, c));
        if tree.nodes[id].depth + 1 >= tree.options.horizon {
            break;
        }
        id = tree.child_node(id, c);
        tree.expand(id)?;
    }
    Ok(out)
}
