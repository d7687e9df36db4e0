#pragma once
// Process memory: the peak resident size each stage reports, and how large blocks are allocated.
//
// Every block of 8 MB or more that operator new hands out (a volume's voxels, a filter's
// buffer) is aligned to 2 MB and advised for transparent huge pages before it is touched, so
// that filling a 100-million-voxel volume takes a few hundred page faults instead of a hundred
// thousand (on the demo phantom this alone takes a third off the segmentation's wall time).
// Freed large blocks stay in the heap for reuse until release_free_memory().
// The replacement is defined in core/memory.cpp and reaches every program that reports peak
// memory; sanitizer builds keep their own allocator.
#include <cstdint>

namespace lungplan {

// Peak resident memory of this process in bytes since the last reset_peak_memory().
std::uint64_t peak_memory_bytes();
// Returns the heap's free blocks to the system (freed large blocks are otherwise kept for reuse
// within a step); the driver calls it after every stage, before the next one's peak is measured.
void release_free_memory();
// Resets the kernel's peak-RSS counter where Linux allows it (so each stage of an in-process
// run reports its own peak); otherwise peak_memory_bytes() keeps the process-wide peak.
void reset_peak_memory();

}  // namespace lungplan
