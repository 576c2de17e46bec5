// physics.md section 8, checks 4 and 5: friction with rotation.
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>

#include "figure.hpp"
#include "frazil/impact.hpp"
#include "frazil/simulation.hpp"

using namespace frazil;

// Check 4: a sphere sliding on the plane without spin rolls from v = 5/7 v0 on, at
// t = 2 v0 / (7 mu g) (kinetic friction decelerates it while torque spins it up).
TEST(Friction, SlidingSphereStartsRollingAtFiveSevenths) {
  omp_set_num_threads(1);
  const double r = 0.015, v0 = 1.0, mu = 0.3, g = 9.81;
  SimConfig c;
  c.particle_material.friction = mu;
  c.wall_material = c.particle_material;
  c.particle_restitution = RestitutionModel::parse({{"model", "constant"}, {"e", 0.3}});
  c.wall_restitution = c.particle_restitution;
  c.gravity = g;
  c.dt = 2e-6;
  c.domain.size_x = c.domain.size_y = 1.0;
  const double m = c.particle_material.density * 4.0 / 3.0 * M_PI * r * r * r;
  const double k = hertz_stiffness(mix(c.particle_material, c.wall_material).e_star, r);
  const double d_static = std::pow(m * g / k, 2.0 / 3.0);
  ParticleInit init;
  init.x = {0.1}; init.y = {0.5}; init.z = {r - d_static};
  init.vx = {v0}; init.vy = {0}; init.vz = {0};
  init.radius = {r};
  Simulation sim(c, init);
  const ParticleState& s = sim.state();
  const double t_roll = 2 * v0 / (7 * mu * g);
  double t_found = -1, v_found = 0;
  while (sim.time() < 2 * t_roll) {
    sim.step();
    const double slip = s.vx[0] - r * s.wy[0];  // contact point velocity (at -r z)
    if (t_found < 0 && slip < 1e-4 * v0) {
      t_found = sim.time();
      v_found = s.vx[0];
    }
  }
  ASSERT_GT(t_found, 0);
  test::figure("check4.rolling_time_over_theory", t_found / t_roll);
  test::figure("check4.rolling_speed_over_v0", v_found / v0);
  EXPECT_NEAR(t_found / t_roll, 1.0, 1e-2);
  EXPECT_NEAR(v_found / v0, 5.0 / 7.0, 2e-3);
  // Rolling without resistance goes on at 5/7 v0.
  EXPECT_NEAR(s.vx[0] / v0, 5.0 / 7.0, 2e-3);
}

// Check 5: oblique impacts. In the gross-sliding regime (large impact angles) the
// tangential impulse is mu times the normal one, so the contact point's tangential
// velocity ratio is 1 - 7/2 mu (1 + e) / tan(theta) for solid spheres (sphere-wall and
// equal spheres alike). At small angles the contact sticks and the tangential velocity
// reverses (ratio < 0), the hallmark of Maw, Barber & Fawcett (1976) and Thornton (1997).
TEST(Friction, ObliqueImpactsFollowStickThenSlideBehaviour) {
  omp_set_num_threads(1);
  const double mu = 0.3, e = 0.5;
  test::WorstOf sliding_error("check5.sliding_ratio_error_max"), e_error("check5.normal_e_error_max");
  for (bool wall : {true, false}) {
    // The theory takes the normal as fixed; two spheres sliding past each other turn it by
    // about v_t t_c / 2R, so the pair runs slowly enough that this stays below 1e-3 rad.
    // The turning normal also feeds the tangential speed into the normal one (centripetal
    // term v_t^2 / 2R), shifting the pair's normal e by about (v_t/v_n)^2 v_n t_c / 2R:
    // 1e-2 at v_t = 10 v_n, so the pair's normal e is held to the target only up to 5 v_n.
    const double vn = wall ? 1.0 : 0.01;
    double prev = -10;
    for (double tan_theta : {0.2, 0.5, 1.0, 2.0, 3.0, 5.0, 10.0}) {
      ImpactSpec s;
      s.wall = wall;
      s.speed = vn;
      s.tangential_speed = tan_theta * vn;
      s.material.friction = mu;
      s.wall_material = s.material;
      s.restitution = RestitutionModel::parse({{"model", "constant"}, {"e", e}});
      const ImpactResult r = run_impact(s);
      if (wall || tan_theta <= 5.0) EXPECT_NEAR(r.e_measured, e, 2e-3) << (wall ? "wall" : "pair") << " tan " << tan_theta;
      const double sliding = 1 - 3.5 * mu * (1 + e) / tan_theta;
      if (wall || tan_theta <= 5.0) e_error.add(r.e_measured - e);
      if (tan_theta >= 3.0) sliding_error.add(r.tangential_ratio - sliding);
      if (tan_theta <= 0.2) test::figure(wall ? "check5.wall_ratio_at_tan0.2" : "check5.pair_ratio_at_tan0.2", r.tangential_ratio);
      if (tan_theta >= 3.0) EXPECT_NEAR(r.tangential_ratio, sliding, 1e-2) << (wall ? "wall" : "pair") << " tan " << tan_theta;
      if (tan_theta <= 0.2) EXPECT_LT(r.tangential_ratio, 0.0) << "tan " << tan_theta;
      if (tan_theta >= 1.0) EXPECT_GT(r.tangential_ratio, prev) << "tan " << tan_theta;
      // Friction never reverses more than an elastic tangential spring could.
      EXPECT_GT(r.tangential_ratio, -1.0);
      prev = r.tangential_ratio;
    }
  }
}
