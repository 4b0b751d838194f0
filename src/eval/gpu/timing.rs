//! Phase timing: where the time of GPU calls goes (packing, upload, kernels, readback).

use super::GpuContext;
use crate::error::Result;

/// Where the time of GPU calls went, summed over the calls since phase timing was switched on
/// ([`GpuContext::set_phase_timing`]), in seconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Phases {
    /// Packing the candidates on the host (the utility's coherent order included).
    pub pack: f64,
    /// Writing the scene and the candidates, until the device holds them.
    pub upload: f64,
    /// The kernels (and, for the utility, the argmax), with the device-side copy of their
    /// outputs into the readback buffer where there is one, until the device is idle.
    pub kernels: f64,
    /// Mapping the readback (or the mapped output) buffer and reading the results out of it.
    pub readback: f64,
}

/// Which part of a call a stretch of time belongs to.
#[derive(Clone, Copy, Debug)]
pub(super) enum Phase {
    Pack,
    Upload,
    Kernels,
    Readback,
}

#[derive(Clone, Copy, Debug)]
pub(super) struct PhaseClock {
    pub(super) since: std::time::Instant,
    pub(super) phases: Phases,
}

impl GpuContext {
    /// Switches phase timing on (from zero) or off. While it is on, every call waits for the
    /// device after its upload and after its kernels, so that [`GpuContext::phases`] can tell
    /// them apart; the waits serialise what would otherwise overlap, so time whole calls with it
    /// off.
    #[cfg(any(test, feature = "testkit"))]
    pub fn set_phase_timing(&mut self, on: bool) {
        self.clock = on.then(|| PhaseClock { since: std::time::Instant::now(), phases: Phases::default() });
    }

    /// The phases of the calls since phase timing was switched on (zero while it is off).
    #[cfg(any(test, feature = "testkit"))]
    pub fn phases(&self) -> Phases {
        self.clock.map(|c| c.phases).unwrap_or_default()
    }

    /// Starts timing a call (a no-op while phase timing is off).
    pub(super) fn clock_start(&mut self) {
        if let Some(c) = &mut self.clock {
            c.since = std::time::Instant::now();
        }
    }

    /// Ends the stretch of `phase` once the device has done all that was queued (a no-op while
    /// phase timing is off).
    pub(super) fn clock_mark(&mut self, phase: Phase) -> Result<()> {
        if self.clock.is_none() {
            return Ok(());
        }
        self.queue.submit([]);
        self.wait_idle()?;
        let c = self.clock.as_mut().expect("checked above");
        let now = std::time::Instant::now();
        let t = (now - c.since).as_secs_f64();
        c.since = now;
        match phase {
            Phase::Pack => c.phases.pack += t,
            Phase::Upload => c.phases.upload += t,
            Phase::Kernels => c.phases.kernels += t,
            Phase::Readback => c.phases.readback += t,
        }
        Ok(())
    }
}
