// Which instruction-set path runs: what the CPU has, and the overrides.
#include <cstdlib>
#include <stdexcept>

#include "frazil/simd.hpp"
// After every other header (its target pragmas).
#include "simd/lane_ops.hpp"

namespace frazil {


bool simd_available(SimdPath path) {
  switch (path) {
    case SimdPath::automatic:
    case SimdPath::scalar:
      return true;
#ifdef FRAZIL_SIMD_X86
    case SimdPath::avx2: {
      static const bool yes = __builtin_cpu_supports("avx2");
      return yes;
    }
    case SimdPath::avx512: {
      static const bool yes = __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") &&
                              __builtin_cpu_supports("avx512vl");
      return yes;
    }
#endif
    default:
      return false;
  }
}

std::vector<SimdPath> simd_paths() {
  std::vector<SimdPath> out;
  for (SimdPath p : {SimdPath::scalar, SimdPath::avx2, SimdPath::avx512})
    if (simd_available(p)) out.push_back(p);
  return out;
}

SimdPath simd_widest() { return simd_paths().back(); }

const char* simd_name(SimdPath path) {
  switch (path) {
    case SimdPath::automatic: return "automatic";
    case SimdPath::scalar: return "scalar";
    case SimdPath::avx2: return "avx2";
    case SimdPath::avx512: return "avx512";
  }
  return "?";
}

SimdPath parse_simd_path(const std::string& name) {
  for (SimdPath p : {SimdPath::automatic, SimdPath::scalar, SimdPath::avx2, SimdPath::avx512})
    if (name == simd_name(p)) return p;
  throw std::invalid_argument("unknown SIMD path '" + name + "' (automatic, scalar, avx2 or avx512)");
}

static SimdPath checked(SimdPath p) {
  if (!simd_available(p))
    throw std::runtime_error(std::string("this CPU cannot run the ") + simd_name(p) + " path");
  return p;
}

SimdPath simd_default() {
  const char* env = std::getenv("FRAZIL_SIMD");
  if (env && *env) {
    const SimdPath p = parse_simd_path(env);
    if (p != SimdPath::automatic) return checked(p);
  }
  return simd_widest();
}

SimdPath simd_resolve(SimdPath path) { return path == SimdPath::automatic ? simd_default() : checked(path); }

}  // namespace frazil
