// The run's ETA: the landing forecast against free fall, and the progress meter against
// synthetic runs whose cost per step rises as a cloud lands (docs/engine.md, "Progress
// and ETA").
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <numbers>

#include "frazil/landing_forecast.hpp"
#include "frazil/progress_meter.hpp"

namespace {

using frazil::forecast_landing;
using frazil::LandingForecast;
using frazil::ParticleState;
using frazil::ProgressMeter;
using frazil::SimConfig;

constexpr double kG = 9.81;

ParticleState particles(const std::vector<double>& z, const std::vector<double>& vz, double r) {
  ParticleState s;
  s.resize(z.size());
  for (std::size_t i = 0; i < z.size(); ++i) {
    s.z[i] = z[i], s.vz[i] = vz[i], s.radius[i] = r;
  }
  return s;
}

TEST(LandingForecast, AParticleAtRestLandsInItsFreeFallTime) {
  SimConfig c;
  const double r = 0.01;
  const LandingForecast f = forecast_landing(particles({1.0}, {0.0}, r), c);
  ASSERT_EQ(f.landing_in.size(), 1u);
  EXPECT_DOUBLE_EQ(f.in_bed_share, 0.0);
  EXPECT_NEAR(f.landing_in[0], std::sqrt(2 * (1.0 - r) / kG), 1e-12);  // z - r = g t^2 / 2
}

TEST(LandingForecast, ARisingParticleFirstFliesUp) {
  SimConfig c;
  const double r = 0.01, v = 2.0, h = 0.5 - r;
  const LandingForecast f = forecast_landing(particles({0.5}, {v}, r), c);
  ASSERT_EQ(f.landing_in.size(), 1u);
  EXPECT_NEAR(f.landing_in[0], (v + std::sqrt(v * v + 2 * kG * h)) / kG, 1e-12);  // h + v t - g t^2/2 = 0
}

TEST(LandingForecast, AHigherParticleLandsOnTheBedTheLowerOnesMake) {
  SimConfig c;
  c.domain.size_x = c.domain.size_y = 0.1;
  const double r = 0.01, phi = 0.6;
  const LandingForecast f = forecast_landing(particles({1.0, 0.5}, {0.0, 0.0}, r), c, phi);
  ASSERT_EQ(f.landing_in.size(), 2u);
  const double layer = 4.0 / 3.0 * std::numbers::pi * r * r * r / (0.01 * phi);  // one sphere's share of the bed's height
  EXPECT_NEAR(f.landing_in[0], std::sqrt(2 * (0.5 - r) / kG), 1e-12);
  EXPECT_NEAR(f.landing_in[1], std::sqrt(2 * (1.0 - r - layer) / kG), 1e-12);
}

TEST(LandingForecast, ABedOnTheGroundIsInTheBed) {
  SimConfig c;
  const double r = 0.01;
  // Two resting on the ground, one on them, one a metre up.
  const LandingForecast f = forecast_landing(particles({r, r, 3 * r, 1.0}, {0, 0, 0, 0}, r), c);
  EXPECT_DOUBLE_EQ(f.in_bed_share, 0.75);
  EXPECT_EQ(f.landing_in.size(), 1u);
}

TEST(LandingForecast, WithoutGroundOrGravityNothingLands) {
  SimConfig c;
  c.domain.ground = false;
  LandingForecast f = forecast_landing(particles({1.0}, {0.0}, 0.01), c);
  EXPECT_DOUBLE_EQ(f.in_bed_share, 1.0);
  EXPECT_TRUE(f.landing_in.empty());
  c.domain.ground = true;
  c.gravity = 0;
  f = forecast_landing(particles({1.0}, {0.0}, 0.01), c);
  EXPECT_DOUBLE_EQ(f.in_bed_share, 1.0);
}

TEST(LandingForecast, TheMeanShareCountsEachLandingFromItsTime) {
  LandingForecast f;
  f.particles = 4;
  f.in_bed_share = 0.25;
  f.landing_in = {0.5, 1.0, 3.0};
  EXPECT_DOUBLE_EQ(f.in_bed_share_after(0.0), 0.25);
  EXPECT_DOUBLE_EQ(f.in_bed_share_after(1.0), 0.75);
  // Over [0, 2]: one in all along, one from 0.5 (1.5 s), one from 1.0 (1 s), one never.
  EXPECT_DOUBLE_EQ(f.mean_in_bed_share(0.0, 2.0), (2.0 + 1.5 + 1.0) / (4 * 2.0));
  // The same a second later: the first two are in, the third lands after the horizon.
  EXPECT_DOUBLE_EQ(f.mean_in_bed_share(1.0, 1.0), 0.75);
}

// A synthetic settle of `steps` steps of `dt`: N particles land one after another, evenly
// spread over [land_from, land_to] of the run's simulated time; a step costs
// air * (1 + (ratio - 1) x) seconds with x the share landed. The meter sees the run up to
// `at` (a share of its steps), with a landing forecast every 5 s of wall time if `forecast`.
struct SyntheticSettle {
  std::int64_t steps = 100000;
  double dt = 5e-6, air = 1e-3, ratio = 8, land_from = 0.3, land_to = 0.6;
  int particles = 1000;

  double landed_share(double t) const {
    const double T = steps * dt, a = land_from * T, b = land_to * T;
    return std::clamp((t - a) / (b - a), 0.0, 1.0);
  }
  double step_cost(std::int64_t k) const { return air * (1 + (ratio - 1) * landed_share(k * dt)); }
  LandingForecast forecast(std::int64_t k) const {
    LandingForecast f;
    f.particles = particles;
    const double T = steps * dt, t = k * dt;
    int in = 0;
    for (int i = 0; i < particles; ++i) {
      const double when = (land_from + (land_to - land_from) * (i + 0.5) / particles) * T;
      if (when <= t) ++in;
      else f.landing_in.push_back(when - t);
    }
    f.in_bed_share = double(in) / particles;
    return f;
  }
  double remaining(std::int64_t from) const {
    double s = 0;
    for (std::int64_t k = from; k < steps; ++k) s += step_cost(k);
    return s;
  }
  // The meter's ETA at step `at * steps`.
  double eta(double at, bool forecast) const {
    using namespace std::chrono;
    const auto t0 = ProgressMeter::Clock::time_point{};
    ProgressMeter m(0, steps, forecast ? dt : 0, t0);
    double wall = 0;
    const auto now = [&] { return t0 + duration_cast<ProgressMeter::Clock::duration>(duration<double>(wall)); };
    if (forecast) m.set_landing(0, this->forecast(0), now());
    const std::int64_t end = std::llround(at * steps);
    for (std::int64_t k = 0; k < end;) {
      const std::int64_t next = std::min(end, k + 64);
      for (; k < next; ++k) wall += step_cost(k);
      m.update(k, now());
      if (forecast && m.wants_landing(now())) m.set_landing(k, this->forecast(k), now());
    }
    return m.eta_s(end);
  }
};

TEST(ProgressMeter, ForeseesWhatTheLandingWillCost) {
  SyntheticSettle run;
  const double truth = run.remaining(20000);  // 20 % in, nothing landed yet
  EXPECT_NEAR(run.eta(0.2, true), truth, 0.15 * truth);
  // The rate alone promises far too early an end (what the meter did before the forecast).
  EXPECT_LT(run.eta(0.2, false), 0.25 * truth);
}

TEST(ProgressMeter, FitsTheBedsCostOnceTheBedHasGrown) {
  SyntheticSettle run;
  run.ratio = 14;  // far from the prior: only the fit over the run's own windows finds it
  const double truth = run.remaining(45000);  // half landed
  EXPECT_NEAR(run.eta(0.45, true), truth, 0.1 * truth);
}

TEST(ProgressMeter, WithEverythingInTheBedTheRateDecides) {
  SyntheticSettle run;
  run.land_from = 0.0, run.land_to = 1e-9;  // landed at once: a constant cost per step
  const double truth = run.remaining(50000);
  EXPECT_NEAR(run.eta(0.5, true), truth, 0.02 * truth);
  EXPECT_NEAR(run.eta(0.5, false), truth, 0.02 * truth);
}

}  // namespace
