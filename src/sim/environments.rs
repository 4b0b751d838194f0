//! The environments of an experiment: environment `e` is a circle world or a floor plan, drawn from
//! the experiment's seed and `e` alone, so that any split of the environments draws the same ones.

use crate::error::Result;
use crate::seeds::{mix_seed, world_seed};
use crate::sim::config::{ExperimentConfig, WorldKind};
use crate::sim::floorplan;
use crate::sim::world::World;

/// Environment `e` of an experiment: a circle world or a floor plan, from the experiment's seed.
pub(crate) fn environment(config: &ExperimentConfig, e: usize) -> Result<World> {
    match config.world_kind {
        WorldKind::Circles => World::generate(&config.world, world_seed(config.seed, e)),
        WorldKind::Maps => {
            floorplan::generate(&config.world, &config.floorplan, mix_seed(config.seed, &[floorplan::FLOORPLAN, e as u64]))
        }
    }
}
