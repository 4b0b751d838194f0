//! `permap info`: the adapters wgpu sees, the one `--backend auto` picks, and its limits.

use anyhow::Result;
use permap::{AdapterSummary, list_adapters};
use permap::{BackendChoice, Evaluator};

fn limits(a: &AdapterSummary) -> String {
    format!(
        "max storage-buffer binding {} MiB, max buffer {} MiB, {} workgroups per dimension, {} invocations per workgroup",
        a.max_storage_buffer_binding_size >> 20,
        a.max_buffer_size >> 20,
        a.max_compute_workgroups_per_dimension,
        a.max_compute_invocations_per_workgroup
    )
}

/// `permap info`.
pub fn run() -> Result<()> {
    let adapters = list_adapters();
    if adapters.is_empty() {
        println!("adapters: none with compute shaders (install a Vulkan driver, e.g. Mesa's lavapipe)");
    } else {
        println!("adapters ({}), best first:", adapters.len());
        for (i, a) in adapters.iter().enumerate() {
            println!(
                "  [{i}] {} ({}, {}){}",
                a.name,
                a.backend,
                a.device_type,
                if a.driver.is_empty() { String::new() } else { format!(", driver {}", a.driver) }
            );
            println!("      {}", limits(a));
        }
    }
    match Evaluator::new(BackendChoice::Auto) {
        Ok(ev) => {
            println!("--backend auto picks: {}", ev.describe());
            if let (Some(adapter), Some(gpu)) = (ev.adapter(), ev.gpu()) {
                println!("  limits in use: {}", limits(adapter));
                println!("  storage binding used per dispatch: at most {} MiB", gpu.max_binding_bytes() >> 20);
            }
        }
        Err(e) => println!("--backend auto: {e}"),
    }
    println!("cpu path: {} threads", rayon::current_num_threads());
    Ok(())
}
