// e -> c mapping (physics.md section 2): the integrator against the closed form, and the
// tables reproducing their target e through the dimensionless equation.
#include <gtest/gtest.h>

#include <cmath>

#include "figure.hpp"
#include "frazil/contact/cor_table.hpp"

using namespace frazil;

TEST(CorTable, IntegratorMatchesTsujiClosedFormWhenForceIsKept) {
  for (double e : {0.01, 0.05, 0.1, 0.3, 0.5, 0.7, 0.9, 0.99}) {
    const double c = tsuji_keep_closed_form(e);
    EXPECT_NEAR(dimensionless_restitution(c, 0.25, ForceRule::keep), e, 1e-7) << "e = " << e;
  }
}

TEST(CorTable, CutRuleGivesHigherRestitutionForTheSameC) {
  // physics.md: with the force cut, the closed-form c for 0.5 gives about 0.55.
  const double e_cut = dimensionless_restitution(tsuji_keep_closed_form(0.5), 0.25, ForceRule::cut);
  test::figure("cor_table.cut_e_for_closed_form_c_of_0.5", e_cut);
  EXPECT_GT(e_cut, 0.53);
  EXPECT_LT(e_cut, 0.57);
}

TEST(CorTable, TablesReproduceTargetForEveryRuleAndExponent) {
  test::WorstOf worst("cor_table.e_error_max");
  for (double b : {0.0, 0.25, 0.5, 1.5}) {
    for (ForceRule rule : {ForceRule::cut, ForceRule::keep}) {
      const CorTable& table = CorTable::get(b, rule);
      for (double e = 0.01; e < 0.9995; e += 0.0371) {
        const double c = table.c_for(e);
        worst.add(dimensionless_restitution(c, b, rule) - e);
        EXPECT_NEAR(dimensionless_restitution(c, b, rule), e, 1e-4)
            << "b = " << b << " rule " << (rule == ForceRule::cut ? "cut" : "keep") << " e = " << e;
      }
      EXPECT_EQ(table.c_for(1.0), 0.0);
    }
  }
}

TEST(CorTable, MapIsMonotone) {
  const CorTable& table = CorTable::get(0.25, ForceRule::cut);
  double prev = 1e9;
  for (int k = 1; k < 1000; ++k) {
    const double c = table.c_for(k / 1000.0);
    EXPECT_LT(c, prev) << "e = " << k / 1000.0;
    prev = c;
  }
}
