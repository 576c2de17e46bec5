// The lane pass of particle-particle contacts on every instruction-set path: the contact
// law (contact_law.inc) and the lane front end (pair_lanes.inc), one source each,
// compiled once per target. Also contact_lanes (simd.hpp), the tests' way in.
#include "pair_lanes.hpp"

// After every other header (its target pragmas).
#include "simd/lane_ops.hpp"

namespace frazil::lanes {

namespace scalar {
using O = simd::Scalar;
#include "frazil/contact/contact_law.inc"
#include "pair_lanes.inc"
}  // namespace scalar

#ifdef FRAZIL_SIMD_X86
#pragma GCC push_options
#pragma GCC target("avx2")
#pragma GCC optimize("fp-contract=off")
namespace avx2 {
using O = simd::Avx2;
#include "frazil/contact/contact_law.inc"
#include "pair_lanes.inc"
}  // namespace avx2
#pragma GCC pop_options

#pragma GCC push_options
#pragma GCC target("avx512f,avx512dq,avx512vl")
#pragma GCC optimize("fp-contract=off")
namespace avx512 {
using O = simd::Avx512;
#include "frazil/contact/contact_law.inc"
#include "pair_lanes.inc"
}  // namespace avx512
#pragma GCC pop_options
#endif

template <bool kT, bool kR>
void run(SimdPath path, const LaneInputs& in, std::uint32_t c0, int count, LaneOut& out, const LawParams& P) {
  int done = 0;
#ifdef FRAZIL_SIMD_X86
  if (path == SimdPath::avx512) done = avx512::run_lanes<kT, kR>(in, c0, count, out, P);
  else if (path == SimdPath::avx2) done = avx2::run_lanes<kT, kR>(in, c0, count, out, P);
#endif
  if (done < count) scalar::pair_lanes<kT, kR>(in, c0, done, count, out, P);
}

template void run<false, false>(SimdPath, const LaneInputs&, std::uint32_t, int, LaneOut&, const LawParams&);
template void run<false, true>(SimdPath, const LaneInputs&, std::uint32_t, int, LaneOut&, const LawParams&);
template void run<true, false>(SimdPath, const LaneInputs&, std::uint32_t, int, LaneOut&, const LawParams&);
template void run<true, true>(SimdPath, const LaneInputs&, std::uint32_t, int, LaneOut&, const LawParams&);

template <bool kT>
void run_walls(SimdPath path, WallLanes& w, int count, const LawParams& P, const ContactParams& params,
               ImpactCounts* impacts) {
  int done = 0;
#ifdef FRAZIL_SIMD_X86
  if (path == SimdPath::avx512) done = avx512::run_wall_lanes<kT>(w, count, P, params, impacts);
  else if (path == SimdPath::avx2) done = avx2::run_wall_lanes<kT>(w, count, P, params, impacts);
#endif
  if (done < count) scalar::wall_lanes<kT>(w, done, count, P, params, impacts);
}

template void run_walls<false>(SimdPath, WallLanes&, int, const LawParams&, const ContactParams&, ImpactCounts*);
template void run_walls<true>(SimdPath, WallLanes&, int, const LawParams&, const ContactParams&, ImpactCounts*);

template <bool kT>
static void contact_lanes_t(SimdPath path, const ContactParams& p, std::size_t count, const ContactGeometry* g,
                            ContactHistory* h, ContactResult* r, double dt) {
  const LawParams P = law_params(p, dt);
  std::size_t done = 0;
#ifdef FRAZIL_SIMD_X86
  if (path == SimdPath::avx512) done = avx512::law_run<kT>(p, P, count, g, h, r);
  else if (path == SimdPath::avx2) done = avx2::law_run<kT>(p, P, count, g, h, r);
#endif
  for (std::size_t k = done; k < count; ++k) scalar::law_lanes<kT>(p, P, k, g, h, r);
}

}  // namespace frazil::lanes

namespace frazil {

void contact_lanes(SimdPath path, const ContactParams& params, bool tangential, std::size_t count,
                   const ContactGeometry* geometry, ContactHistory* history, ContactResult* result, double dt) {
  path = simd_resolve(path);
  if (tangential) lanes::contact_lanes_t<true>(path, params, count, geometry, history, result, dt);
  else lanes::contact_lanes_t<false>(path, params, count, geometry, history, result, dt);
}

}  // namespace frazil
