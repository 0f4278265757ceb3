#pragma once
// Process-wide runtime settings every lde program applies once at start
// (docs/architecture.md#runtime-threads-and-memory).
//
// These VMs hand freed pages back to their host: touching fresh memory costs ~12 µs per 4 KiB page
// (0.33 GB/s), against ~18 GB/s for memory already mapped. glibc serves large blocks with mmap and
// trims its heap on free, so a training step that frees and reallocates its activations pays the
// page faults again every step. keep_freed_memory() makes glibc keep what it freed for reuse.

namespace lde::core {

/// Makes glibc malloc keep freed memory mapped for reuse: no mmap for large blocks
/// (M_MMAP_MAX = 0) and no trimming of the heap below 2 GiB of free top (M_TRIM_THRESHOLD, an
/// int). Idempotent and
/// thread-safe; a no-op with another C library. Returns true when the settings were applied.
bool keep_freed_memory();

}  // namespace lde::core
