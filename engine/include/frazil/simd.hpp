#pragma once
// Instruction-set paths of the hot loops (the contact law in lanes, the Verlet loops).
// Every path gives the same bits (docs/engine.md, "Same bits on every path"); the
// widest the CPU has runs unless a path is forced: SimConfig::simd for one simulation
// (the command line's --simd sets it), or the FRAZIL_SIMD environment variable (scalar,
// avx2, avx512), which is what `automatic` resolves to where it is set.
#include <cstddef>
#include <string>
#include <vector>

#include "frazil/contact/contact_law.hpp"

namespace frazil {

enum class SimdPath { automatic, scalar, avx2, avx512 };

// Whether this CPU (and this build) can run the path; automatic and scalar always can.
bool simd_available(SimdPath path);
// The paths this CPU can run, scalar first.
std::vector<SimdPath> simd_paths();
// The widest path the CPU has.
SimdPath simd_widest();
// What `automatic` means: FRAZIL_SIMD's path where it is set, else the widest. Throws
// std::runtime_error for a path the CPU cannot run, std::invalid_argument for a name
// that is not one.
SimdPath simd_default();
// A requested path resolved: automatic -> simd_default(); a path the CPU lacks throws.
SimdPath simd_resolve(SimdPath path);
const char* simd_name(SimdPath path);
// "automatic", "scalar", "avx2", "avx512" -> the path; throws std::invalid_argument.
SimdPath parse_simd_path(const std::string& name);

// The contact law on `count` contacts given one by one (geometry, history in and out),
// run on `path` in lanes as wide as the path's (the rest, if any, on plain doubles):
// for tests, which compare every path with contact_force, contact by contact.
void contact_lanes(SimdPath path, const ContactParams& params, bool tangential, std::size_t count,
                   const ContactGeometry* geometry, ContactHistory* history, ContactResult* result, double dt);

}  // namespace frazil
