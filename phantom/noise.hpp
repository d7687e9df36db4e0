#pragma once
// Seeded noise shared by the phantom's renderers: a hashed standard normal and a smooth random
// texture (hashed values on a coarse lattice, trilinearly interpolated). Both depend only on the
// seed and the point, never on the thread that asks.
#include <cstdint>

#include "core/grid.hpp"

namespace lungplan::phantom {

// A standard normal value for a key (Box-Muller on a splitmix64 hash).
double hash_normal(std::uint64_t key);
// A smooth field of standard deviation about 0.5 with features of `cell` mm.
double texture(const Vec3& p, std::uint64_t seed, double cell);

}  // namespace lungplan::phantom
