// physics.md section 8, checks 1-3: single impacts through the whole engine.
#include <gtest/gtest.h>
#include <omp.h>

#include <cmath>

#include "figure.hpp"
#include "frazil/impact.hpp"

using namespace frazil;

class ImpactTest : public ::testing::Test {
 protected:
  void SetUp() override { omp_set_num_threads(1); }
};

// Check 1: measured e equals the target within 1e-3 for e in [0.05, 0.99] and v0 from
// 0.01 to 10 m/s, sphere-sphere and sphere-wall, for both force rules.
TEST_F(ImpactTest, RestitutionMatchesTargetAcrossSpeedsPairsAndRules) {
  test::WorstOf e_error("check1.e_error_max"), ledger("check1.ledger_residual_max");
  for (ForceRule rule : {ForceRule::cut, ForceRule::keep}) {
    for (bool wall : {false, true}) {
      for (double e : {0.05, 0.3, 0.5, 0.7, 0.9, 0.99}) {
        for (double v : {0.01, 0.1, 1.0, 10.0}) {
          ImpactSpec s;
          s.speed = v;
          s.wall = wall;
          s.rule = rule;
          s.restitution = RestitutionModel::parse({{"model", "constant"}, {"e", e}, {"e_min", 0.001}});
          const ImpactResult r = run_impact(s);
          EXPECT_NEAR(r.e_measured, e, 1e-3) << "e " << e << " v " << v << (wall ? " wall" : " pair")
                                             << (rule == ForceRule::cut ? " cut" : " keep");
          e_error.add(r.e_measured - e);
          ledger.add(r.ledger_residual);
          // The ledger books the loss (1 - e^2 of the energy) to round-off.
          EXPECT_LT(std::fabs(r.ledger_residual), 1e-9) << "e " << e << " v " << v;
        }
      }
    }
  }
}

// The whole damping family keeps e independent of v0 (the point of the exponents b_m, b_K, b_v).
TEST_F(ImpactTest, EveryDampingExponentGivesVelocityIndependentRestitution) {
  for (double b : {0.0, 0.5, 1.5}) {
    for (double v : {0.01, 1.0, 10.0}) {
      ImpactSpec s;
      s.speed = v;
      s.damping_b = b;
      s.restitution = RestitutionModel::parse({{"model", "constant"}, {"e", 0.6}});
      const ImpactResult r = run_impact(s);
      EXPECT_NEAR(r.e_measured, 0.6, 1e-3) << "b " << b << " v " << v;
    }
  }
}

// Check 2: elastic impact against Hertz theory (computed independently in run_impact with
// the Beta function) within 0.5%, energy conserved to 1e-6.
TEST_F(ImpactTest, ElasticImpactMatchesHertzTheory) {
  test::WorstOf tc("check2.contact_time_rel_error_max"), dm("check2.max_overlap_rel_error_max"),
      fm("check2.peak_force_rel_error_max"), en("check2.energy_rel_error_max");
  for (bool wall : {false, true}) {
    for (double v : {0.1, 1.0, 2.0}) {
      ImpactSpec s;
      s.speed = v;
      s.wall = wall;
      s.elastic = true;
      const ImpactResult r = run_impact(s);
      EXPECT_NEAR(r.contact_time / r.hertz_contact_time, 1.0, 5e-3);
      EXPECT_NEAR(r.max_overlap / r.hertz_max_overlap, 1.0, 5e-3);
      EXPECT_NEAR(r.peak_force / r.hertz_peak_force, 1.0, 5e-3);
      EXPECT_LT(std::fabs(r.energy_error), 1e-6);
      tc.add(r.contact_time / r.hertz_contact_time - 1);
      dm.add(r.max_overlap / r.hertz_max_overlap - 1);
      fm.add(r.peak_force / r.hertz_peak_force - 1);
      en.add(r.energy_error);
    }
  }
  // physics.md quotes t_c of about 135 us at 1 m/s for the seed's ice, particle-particle.
  ImpactSpec s;
  s.elastic = true;
  EXPECT_NEAR(run_impact(s).contact_time, 135e-6, 2e-6);
}

// Check 3: with the Higa profile the rebound follows e(v0) over [v_c/10, 20 v_c].
TEST_F(ImpactTest, HigaProfileIsFollowed) {
  const double v_c = 0.5;
  test::WorstOf err("check3.e_error_max");
  for (bool wall : {false, true}) {
    for (double v = v_c / 10; v <= 20 * v_c * 1.0001; v *= std::pow(200.0, 1.0 / 12)) {
      ImpactSpec s;
      s.speed = v;
      s.wall = wall;
      s.restitution = RestitutionModel::parse({{"model", "higa"}, {"e_max", 0.89}, {"v_c", v_c}});
      const ImpactResult r = run_impact(s);
      // The profile written out independently of the model's source (Higa et al. 1998).
      const double l = std::log10(v / v_c), higa = v <= v_c ? 0.89 : 0.89 * std::pow(v / v_c, -l);
      EXPECT_NEAR(r.e_measured, higa, 1e-3) << "v " << v;
      err.add(r.e_measured - higa);
    }
  }
}
