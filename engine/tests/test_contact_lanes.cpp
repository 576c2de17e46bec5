// Every instruction-set path of the contact law against contact_force, contact by
// contact, on random contacts of every kind: the same bits (docs/engine.md, "Same bits on
// every path"). Built a second time with one term of the AVX2 path changed
// (FRAZIL_MUTATE_LANES, engine/CMakeLists.txt), where it must report the difference.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "frazil/contact/contact_law.hpp"
#include "frazil/simd.hpp"

using namespace frazil;

namespace {

struct LawSetup {
  std::string name;
  ContactParams params;
  bool tangential;
};

ContactParams make(double b, ForceRule rule, const Material& a, const Material& w, bool rolling,
                   double ratio_t) {
  ContactParams p;
  p.material = mix(a, w);
  p.damping.b = b;
  p.rule = rule;
  p.cor = &CorTable::get(b, rule);
  p.restitution = RestitutionModel::parse({{"model", "higa"}, {"e_max", 0.89}, {"v_c", 0.5}});
  p.tangential = TangentialModel::mindlin;
  p.tangential_damping_ratio = ratio_t;
  p.rolling = rolling ? RollingModel::constant_torque : RollingModel::none;
  return p;
}

std::vector<LawSetup> setups() {
  Material ice, wall, sticky;
  wall.youngs_modulus = 70e9;
  wall.poisson_ratio = 0.22;
  wall.friction = 0.5;
  sticky.rolling_friction = 0.05;
  sticky.friction = 0.6;
  std::vector<LawSetup> s;
  s.push_back({"tsuji, frictional", make(0.25, ForceRule::cut, ice, ice, false, 0.3), true});
  s.push_back({"tsuji, frictionless", make(0.25, ForceRule::cut, ice, ice, false, 0.0), false});
  s.push_back({"tsuji, wall", make(0.25, ForceRule::cut, ice, wall, false, 0.3), true});
  s.push_back({"tsuji, rolling", make(0.25, ForceRule::cut, sticky, sticky, true, 0.3), true});
  s.push_back({"rolling, frictionless", make(0.25, ForceRule::keep, sticky, sticky, true, 0.0), false});
  s.push_back({"kuwabara-kono, keep", make(0.5, ForceRule::keep, ice, ice, false, 0.1), true});
  s.push_back({"hunt-crossley, cut", make(1.5, ForceRule::cut, ice, ice, false, 0.2), true});
  return s;
}

enum class Kind { approach, loading, unloading, sticking, sliding, release, wall, polydisperse };
constexpr Kind kKinds[] = {Kind::approach, Kind::loading, Kind::unloading, Kind::sticking,
                           Kind::sliding,  Kind::release, Kind::wall,      Kind::polydisperse};

// A random contact of the given kind and a history it could have come with.
void random_contact(std::mt19937_64& rng, const LawSetup& s, Kind kind, ContactGeometry& g, ContactHistory& h) {
  std::uniform_real_distribution<double> u(0.0, 1.0);
  auto sym = [&] { return 2 * u(rng) - 1; };
  const double ri = 0.002 + 0.018 * u(rng);
  const double rj = kind == Kind::polydisperse ? ri * (0.1 + 5 * u(rng)) : ri * (0.9 + 0.2 * u(rng));
  const double m_i = 917 * 4.18879 * ri * ri * ri, m_j = 917 * 4.18879 * rj * rj * rj;
  if (kind == Kind::wall) {
    const int axis = static_cast<int>(u(rng) * 5);
    g.n = axis == 0 ? Vec3{0, 0, -1} : axis == 1 ? Vec3{-1, 0, 0} : axis == 2 ? Vec3{1, 0, 0} : axis == 3 ? Vec3{0, -1, 0} : Vec3{0, 1, 0};
    g.r_star = ri;
    g.m_star = m_i;
  } else {
    Vec3 n{sym(), sym(), sym()};
    const double len = std::sqrt(dot(n, n));
    g.n = (1.0 / len) * n;
    g.r_star = ri * rj / (ri + rj);
    g.m_star = m_i * m_j / (m_i + m_j);
  }
  const double d_scale = 1e-4 * g.r_star * (0.01 + u(rng));
  const double speed = 0.01 + 2 * u(rng);
  g.v_rel = Vec3{speed * sym(), speed * sym(), speed * sym()};
  g.w_rel = Vec3{50 * sym(), 50 * sym(), 50 * sym()};
  if (u(rng) < 0.1) g.w_rel = g.w_rel - dot(g.w_rel, g.n) * g.n;  // pure rolling
  if (u(rng) < 0.05) g.w_rel = Vec3{};                            // no rolling at all
  double vn = dot(g.v_rel, g.n);
  const bool approaching = kind == Kind::approach || kind == Kind::loading;
  if ((approaching && vn > 0) || (kind == Kind::unloading && vn < 0)) {
    g.v_rel = g.v_rel - (2 * vn) * g.n;
    vn = -vn;
  }
  g.v_n = dot(g.v_rel, g.n);
  h = ContactHistory{};
  g.overlap = d_scale;
  if (kind == Kind::approach) return;  // first touch: no history
  h.overlap_prev = kind == Kind::unloading ? d_scale * (1 + 0.2 * u(rng)) : d_scale * (0.5 + 0.5 * u(rng));
  if (kind == Kind::release) {
    g.overlap = -d_scale * u(rng);
    if (u(rng) < 0.1) g.overlap = 0.0;
  }
  h.damping_coeff = stored_damping(s.params, -speed, g.r_star, g.m_star);
  const double f_scale = 4.0 / 3.0 * s.params.material.e_star * std::sqrt(g.r_star * h.overlap_prev) * h.overlap_prev;
  h.force_prev = Vec3{f_scale * sym(), f_scale * sym(), f_scale * sym()} + f_scale * g.n;
  if (s.tangential) {
    const double cap = s.params.material.friction * f_scale;
    const double k = kind == Kind::sticking ? 0.05 : kind == Kind::sliding ? 3.0 : 1.2 * u(rng);
    Vec3 sp{sym(), sym(), sym()};
    sp = sp - dot(sp, g.n) * g.n;
    if (u(rng) < 0.8) sp = sp + (0.05 * sym()) * g.n;  // a little out of the plane: rotated back
    const double len = std::sqrt(dot(sp, sp));
    h.spring = (k * cap / len) * sp;
    if (kind == Kind::sticking) g.v_rel = g.v_rel - (dot(g.v_rel, g.n) * 0.999) * g.n;
    if (kind == Kind::sticking) g.v_rel = 1e-3 * g.v_rel;
    g.v_n = dot(g.v_rel, g.n);
  }
}

bool same(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

// The first field in which two results (or histories) differ, or "".
std::string first_difference(const ContactResult& a, const ContactHistory& ha, const ContactResult& b,
                             const ContactHistory& hb) {
  const std::pair<const char*, std::pair<double, double>> f[] = {
      {"force.x", {a.force_on_j.x, b.force_on_j.x}},
      {"force.y", {a.force_on_j.y, b.force_on_j.y}},
      {"force.z", {a.force_on_j.z, b.force_on_j.z}},
      {"tangential.x", {a.tangential.x, b.tangential.x}},
      {"tangential.y", {a.tangential.y, b.tangential.y}},
      {"tangential.z", {a.tangential.z, b.tangential.z}},
      {"rolling.x", {a.rolling_on_i.x, b.rolling_on_i.x}},
      {"rolling.y", {a.rolling_on_i.y, b.rolling_on_i.y}},
      {"rolling.z", {a.rolling_on_i.z, b.rolling_on_i.z}},
      {"dissipated_normal", {a.dissipated_normal, b.dissipated_normal}},
      {"dissipated_tangential", {a.dissipated_tangential, b.dissipated_tangential}},
      {"dissipated_slip", {a.dissipated_slip, b.dissipated_slip}},
      {"dissipated_stiffness", {a.dissipated_stiffness, b.dissipated_stiffness}},
      {"dissipated_rolling", {a.dissipated_rolling, b.dissipated_rolling}},
      {"history.damping", {ha.damping_coeff, hb.damping_coeff}},
      {"history.overlap", {ha.overlap_prev, hb.overlap_prev}},
      {"history.force.x", {ha.force_prev.x, hb.force_prev.x}},
      {"history.force.y", {ha.force_prev.y, hb.force_prev.y}},
      {"history.force.z", {ha.force_prev.z, hb.force_prev.z}},
      {"history.spring.x", {ha.spring.x, hb.spring.x}},
      {"history.spring.y", {ha.spring.y, hb.spring.y}},
      {"history.spring.z", {ha.spring.z, hb.spring.z}},
  };
  for (const auto& [name, v] : f)
    if (!same(v.first, v.second)) {
      char buf[160];
      std::snprintf(buf, sizeof buf, "%s: %.17g against %.17g", name, v.first, v.second);
      return buf;
    }
  return "";
}

}  // namespace

TEST(ContactLanes, EveryPathGivesTheBitsOfContactForce) {
#ifdef FRAZIL_MUTATE_LANES
  if (!simd_available(SimdPath::avx2)) {
    std::printf("no avx2 path on this CPU\n");
    return;
  }
#endif
  const double dt = 5e-6;
  std::mt19937_64 rng(17);
  for (const LawSetup& s : setups()) {
    // 2000 contacts of each kind, shuffled together, so that lanes mix kinds.
    std::vector<ContactGeometry> g;
    std::vector<ContactHistory> h0;
    for (int k = 0; k < 2000; ++k)
      for (Kind kind : kKinds) {
        ContactGeometry gg;
        ContactHistory hh;
        random_contact(rng, s, kind, gg, hh);
        g.push_back(gg);
        h0.push_back(hh);
      }
    std::vector<std::size_t> order(g.size());
    for (std::size_t k = 0; k < order.size(); ++k) order[k] = k;
    std::shuffle(order.begin(), order.end(), rng);
    std::vector<ContactGeometry> gs(g.size());
    std::vector<ContactHistory> hs(g.size());
    for (std::size_t k = 0; k < order.size(); ++k) {
      gs[k] = g[order[k]];
      hs[k] = h0[order[k]];
    }
    // The reference: contact_force, one contact at a time.
    std::vector<ContactHistory> h_ref = hs;
    std::vector<ContactResult> r_ref(gs.size());
    int sliding = 0, released = 0, first = 0, rolling = 0;
    for (std::size_t k = 0; k < gs.size(); ++k) {
      first += h_ref[k].overlap_prev <= 0;
      r_ref[k] = s.tangential ? contact_force<true>(s.params, gs[k], h_ref[k], dt)
                              : contact_force<false>(s.params, gs[k], h_ref[k], dt);
      released += gs[k].overlap <= 0;
      rolling += r_ref[k].dissipated_rolling > 0;
      if (s.tangential && gs[k].overlap > 0) {
        const double fn = dot(r_ref[k].force_on_j - r_ref[k].tangential, gs[k].n);
        sliding += dot(r_ref[k].tangential, r_ref[k].tangential) >= 0.999999 * s.params.material.friction *
                                                                     s.params.material.friction * fn * fn;
      }
    }
    EXPECT_GT(released, 1000) << s.name;
    EXPECT_GT(first, 1000) << s.name;
    if (s.tangential) EXPECT_GT(sliding, 1000) << s.name;
    if (s.params.rolling == RollingModel::constant_torque) EXPECT_GT(rolling, 1000) << s.name;
    for (SimdPath path : simd_paths()) {
      std::vector<ContactHistory> h = hs;
      std::vector<ContactResult> r(gs.size());
      // Odd counts leave a remainder for the plain-double tail too.
      contact_lanes(path, s.params, s.tangential, gs.size() - 3, gs.data(), h.data(), r.data(), dt);
      contact_lanes(path, s.params, s.tangential, 3, gs.data() + gs.size() - 3, h.data() + gs.size() - 3,
                    r.data() + gs.size() - 3, dt);
      int wrong = 0;
      for (std::size_t k = 0; k < gs.size(); ++k) {
        const std::string diff = first_difference(r[k], h[k], r_ref[k], h_ref[k]);
        if (!diff.empty() && ++wrong <= 3)
          ADD_FAILURE() << "contact " << k << " (" << s.name << ") differs from contact_force on the "
                        << simd_name(path) << " path: " << diff;
      }
      EXPECT_EQ(wrong, 0) << s.name << ", " << simd_name(path);
    }
  }
}

TEST(ContactLanes, PathsAreNamedAndChecked) {
  EXPECT_EQ(parse_simd_path("avx2"), SimdPath::avx2);
  EXPECT_EQ(parse_simd_path("scalar"), SimdPath::scalar);
  EXPECT_THROW(parse_simd_path("sse9"), std::invalid_argument);
  EXPECT_EQ(simd_paths().front(), SimdPath::scalar);
  EXPECT_EQ(simd_resolve(SimdPath::scalar), SimdPath::scalar);
  for (SimdPath p : {SimdPath::avx2, SimdPath::avx512})
    if (!simd_available(p)) EXPECT_THROW(simd_resolve(p), std::runtime_error);
}
