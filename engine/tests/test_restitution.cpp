#include <gtest/gtest.h>

#include <cmath>

#include "frazil/contact/restitution.hpp"

using namespace frazil;

TEST(Restitution, HigaProfile) {
  RestitutionModel m;
  m.kind = RestitutionModel::Kind::higa;
  m.e_max = 0.89;
  m.v_c = 0.5;
  m.finalize();
  EXPECT_DOUBLE_EQ(m(0.1), 0.89);
  EXPECT_DOUBLE_EQ(m(0.5), 0.89);
  // log10 e falls with the square of log10(v/v_c): at v = 10 v_c, e = e_max / 10.
  EXPECT_NEAR(m(5.0), 0.089, 1e-12);
  EXPECT_NEAR(m(1.0), 0.89 * std::pow(2.0, -std::log10(2.0)), 1e-12);
}

TEST(Restitution, FloorsApply) {
  RestitutionModel m;
  m.kind = RestitutionModel::Kind::higa;
  m.e_max = 0.89;
  m.v_c = 0.01;
  m.e_min = 0.05;
  m.v_min = 1e-3;
  m.finalize();
  EXPECT_DOUBLE_EQ(m(1000.0), 0.05);  // far above v_c: the e floor
  EXPECT_DOUBLE_EQ(m(0.0), 0.89);     // at rest: v floor, still well defined
}

TEST(Restitution, TableIsMonotoneAndInterpolates) {
  RestitutionModel m;
  m.kind = RestitutionModel::Kind::table;
  m.table_v = {0.1, 0.5, 1.0, 3.0};
  m.table_e = {0.9, 0.8, 0.6, 0.3};
  m.finalize();
  for (std::size_t k = 0; k < m.table_v.size(); ++k) EXPECT_NEAR(m(m.table_v[k]), m.table_e[k], 1e-14);
  EXPECT_DOUBLE_EQ(m(0.01), 0.9);  // clamped at the ends
  EXPECT_DOUBLE_EQ(m(10.0), 0.3);
  double prev = 1;
  for (double v = 0.1; v <= 3.0; v *= 1.01) {
    const double e = m(v);
    EXPECT_LE(e, prev + 1e-15);
    prev = e;
  }
}
