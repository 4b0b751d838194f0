//! Phase timing: where the time of GPU calls goes (packing, upload, kernels, readback).

/// Where the time of GPU calls went, summed over the calls since phase timing was switched on
/// (`GpuContext::set_phase_timing`), in seconds.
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

/// The phases so far and the start of the current stretch.
#[derive(Clone, Copy, Debug)]
pub(super) struct PhaseClock {
    since: std::time::Instant,
    pub(super) phases: Phases,
}

impl PhaseClock {
    /// A clock from zero, running from now.
    #[cfg(any(test, feature = "testkit"))]
    pub(super) fn new() -> PhaseClock {
        PhaseClock { since: std::time::Instant::now(), phases: Phases::default() }
    }

    /// Restarts the current stretch (the start of a call).
    pub(super) fn restart(&mut self) {
        self.since = std::time::Instant::now();
    }

    /// Ends the current stretch and adds it to `phase`.
    pub(super) fn add(&mut self, phase: Phase) {
        let now = std::time::Instant::now();
        let t = (now - self.since).as_secs_f64();
        self.since = now;
        match phase {
            Phase::Pack => self.phases.pack += t,
            Phase::Upload => self.phases.upload += t,
            Phase::Kernels => self.phases.kernels += t,
            Phase::Readback => self.phases.readback += t,
        }
    }
}
