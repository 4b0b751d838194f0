//! The buffers a context keeps: one slot per binding of the kernels, plus the staging and readback
//! buffers, each with its usages.

/// The cached buffers, one per binding plus the readback buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Slot {
    Params,
    Targets,
    Parabolas,
    Poses,
    Classes,
    Candidates,
    /// Binding 6, each kernel's side input: the reach masks of its workgroups (after the
    /// candidates' pitches for the utility in 3D).
    Side,
    Output,
    Partials,
    /// Binding 9: the visibility factor's [`crate::eval::layout::MapParams`].
    MapParams,
    /// Binding 10: the targets as the visibility factor sees them.
    MapTargets,
    /// Binding 11: the map, a clearance byte per cell (unless the texture holds it).
    MapCells,
    Readback,
    /// The host-visible buffer that candidates are uploaded through.
    Staging,
}

pub(super) const SLOT_COUNT: usize = 14;

impl Slot {
    /// The buffer's usages; with `mapped`, the host maps the candidate, side and output buffers
    /// themselves (adapters that share the host's memory).
    pub(super) fn usage(self, mapped: bool) -> wgpu::BufferUsages {
        use wgpu::BufferUsages as U;
        let map = |usage: U| if mapped { usage } else { U::empty() };
        match self {
            Slot::Params | Slot::MapParams => U::UNIFORM | U::COPY_DST,
            Slot::Output => U::STORAGE | U::COPY_SRC | U::COPY_DST | map(U::MAP_READ),
            Slot::Candidates | Slot::Side => U::STORAGE | U::COPY_DST | map(U::MAP_WRITE),
            Slot::Partials => U::STORAGE | U::COPY_SRC,
            Slot::Readback => U::MAP_READ | U::COPY_DST,
            Slot::Staging => U::MAP_WRITE | U::COPY_SRC,
            Slot::Targets | Slot::Parabolas | Slot::Poses => U::UNIFORM | U::STORAGE | U::COPY_DST,
            _ => U::STORAGE | U::COPY_DST,
        }
    }
}

/// Bytes of the smallest buffer of any slot (at least one element of every bound struct).
pub(super) const MIN_BUFFER_BYTES: u64 = 64;
