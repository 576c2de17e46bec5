// The restitution models and their registry (restitution.hpp; issue 30): each model's
// e(v0) against values computed by hand, the floors, the field checks, the profile.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>

#include "frazil/contact/restitution.hpp"
#include "frazil/job.hpp"

using namespace frazil;
using nlohmann::json;

namespace {

// The JobError a parse throws, as "field: why" (empty if none).
std::string refusal(const json& j) {
  try {
    parse_restitution(j, "restitution");
  } catch (const JobError& e) {
    return e.field() + ": " + e.why();
  }
  return "";
}

}  // namespace

TEST(Restitution, HigaProfile) {
  const RestitutionModel m = RestitutionModel::parse({{"model", "higa"}, {"e_max", 0.89}, {"v_c", 0.5}});
  EXPECT_DOUBLE_EQ(m(0.1), 0.89);
  EXPECT_DOUBLE_EQ(m(0.5), 0.89);
  // log10 e falls with the square of log10(v/v_c): at v = 10 v_c, e = e_max / 10.
  EXPECT_NEAR(m(5.0), 0.089, 1e-12);
  EXPECT_NEAR(m(1.0), 0.89 * std::pow(2.0, -std::log10(2.0)), 1e-12);
  EXPECT_EQ(m.label(), "Higa e_max 0.89, v_c 0.5 m/s");
}

TEST(Restitution, FloorsApply) {
  const RestitutionModel m = RestitutionModel::parse(
      {{"model", "higa"}, {"e_max", 0.89}, {"v_c", 0.01}, {"e_min", 0.05}, {"v_min", 1e-3}});
  EXPECT_DOUBLE_EQ(m(1000.0), 0.05);  // far above v_c: the e floor
  EXPECT_DOUBLE_EQ(m(0.0), 0.89);     // at rest: v floor, still well defined
}

TEST(Restitution, TableIsMonotoneAndInterpolates) {
  const std::vector<double> v = {0.1, 0.5, 1.0, 3.0}, e = {0.9, 0.8, 0.6, 0.3};
  json pts = json::array();
  for (std::size_t k = 0; k < v.size(); ++k) pts.push_back({v[k], e[k]});
  const RestitutionModel m = RestitutionModel::parse({{"model", "table"}, {"points", pts}});
  for (std::size_t k = 0; k < v.size(); ++k) EXPECT_NEAR(m(v[k]), e[k], 1e-14);
  EXPECT_DOUBLE_EQ(m(0.01), 0.9);  // clamped at the ends
  EXPECT_DOUBLE_EQ(m(10.0), 0.3);
  double prev = 1;
  for (double x = 0.1; x <= 3.0; x *= 1.01) {
    EXPECT_LE(m(x), prev + 1e-15);
    prev = m(x);
  }
  EXPECT_EQ(m.label(), "table (4 points)");
}

// Bridges, Hatzes & Lin (1984): elastic up to v_c, then e = (v0/v_c)^(-p); with their
// v_c = 7.7e-5 m/s and p = 0.234, e = 0.10900 at 1 m/s (12987^-0.234, by hand).
TEST(Restitution, PowerLawOfBridgesEtAl) {
  const json bridges = {{"model", "power_law"}, {"v_c", 7.7e-5}, {"p", 0.234}, {"v_min", 1e-6}};
  const RestitutionModel m = RestitutionModel::parse(bridges);
  EXPECT_EQ(m(7e-5), 1.0);
  EXPECT_NEAR(m(1.0), 0.1090031, 1e-7);
  EXPECT_NEAR(m(10 * 7.7e-5), std::pow(10.0, -0.234), 1e-12);
  EXPECT_NEAR(m(1e6), 0.01, 1e-15);  // (1.3e10)^-0.234 = 0.0043: the floor e_min
  EXPECT_EQ(m.label(), "power law (v0/v_c)^-0.234, v_c 7.7e-05 m/s");
  // With the default v_min = 1e-4 m/s above v_c, a contact starting at rest takes e(v_min).
  EXPECT_NEAR(RestitutionModel::parse({{"model", "power_law"}, {"v_c", 7.7e-5}, {"p", 0.234}})(0.0),
              std::pow(1e-4 / 7.7e-5, -0.234), 1e-15);
}

TEST(Restitution, ConstantAndItsLabel) {
  const RestitutionModel m = RestitutionModel::parse({{"model", "constant"}, {"e", 0.5}});
  EXPECT_EQ(m(0.0), 0.5);
  EXPECT_EQ(m(100.0), 0.5);
  EXPECT_EQ(m.label(), "e = 0.5");
  EXPECT_EQ(RestitutionModel()(1.0), 0.5);  // the schema's default model
  // e below the floor is refused, not silently raised to it.
  EXPECT_EQ(refusal({{"model", "constant"}, {"e", 0.005}}).rfind("restitution.e: ", 0), 0u);
  EXPECT_EQ(RestitutionModel::parse({{"model", "constant"}, {"e", 0.005}, {"e_min", 0.002}})(1.0), 0.005);
}

// Every model the schema names is registered, and no other (one list of names).
TEST(Restitution, TheRegistryHoldsTheSchemasModels) {
  std::ifstream in(std::string(FRAZIL_PROTO_DIR) + "/job.schema.json");
  const json schema = json::parse(in);
  std::vector<std::string> listed = schema["definitions"]["restitution"]["properties"]["model"]["enum"];
  std::sort(listed.begin(), listed.end());
  EXPECT_EQ(restitution_model_names(), listed);
  EXPECT_EQ(schema["definitions"]["restitution"]["allOf"].size(), listed.size());  // one block per model
}

// An unknown model names restitution.model and lists the known ones; so does the
// registry itself for a caller that skips the schema.
TEST(Restitution, AnUnknownModelNamesTheFieldAndTheKnownModels) {
  const std::string why = refusal({{"model", "bogus"}, {"e", 0.5}});
  EXPECT_EQ(why.rfind("restitution.model: ", 0), 0u) << why;
  for (const std::string& name : restitution_model_names()) EXPECT_NE(why.find(name), std::string::npos) << why;
  try {
    RestitutionModel::parse({{"model", "bogus"}}, "wall.restitution");
    ADD_FAILURE() << "no error";
  } catch (const JobError& e) {
    EXPECT_EQ(e.field(), "wall.restitution.model");
    for (const std::string& name : restitution_model_names()) EXPECT_NE(e.why().find(name), std::string::npos) << e.why();
  }
}

// A field of another model is refused, naming it, by the schema and by the model's own
// parser alike: one case per model (a field that belongs to some other model).
TEST(Restitution, AForeignFieldIsRefusedForEveryModel) {
  const std::vector<std::pair<json, std::string>> cases = {
      {{{"model", "constant"}, {"e", 0.5}, {"v_c", 0.5}}, "v_c"},
      {{{"model", "higa"}, {"e_max", 0.89}, {"v_c", 0.5}, {"e", 0.5}}, "e"},
      {{{"model", "table"}, {"points", {{0.1, 0.9}, {1.0, 0.5}}}, {"e_max", 0.9}}, "e_max"},
      {{{"model", "power_law"}, {"v_c", 0.01}, {"p", 0.2}, {"e", 0.5}}, "e"},
  };
  std::vector<std::string> covered;
  for (const auto& [doc, foreign] : cases) {
    covered.push_back(doc["model"]);
    const std::string why = refusal(doc);
    EXPECT_EQ(why.rfind("restitution." + foreign + ": ", 0), 0u) << doc.dump() << " -> " << why;
    try {
      RestitutionModel::parse(doc);  // the registry's own check, without the schema
      ADD_FAILURE() << doc.dump();
    } catch (const JobError& e) {
      EXPECT_EQ(e.field(), "restitution." + foreign);
    }
  }
  std::sort(covered.begin(), covered.end());
  EXPECT_EQ(covered, restitution_model_names());
}

// The sampled profile: whole decades covering [0.01, 10] m/s and the model's span, 40
// points a decade, e from the model itself.
TEST(Restitution, TheProfileSamplesTheModel) {
  const RestitutionModel m = RestitutionModel::parse({{"model", "higa"}, {"e_max", 0.89}, {"v_c", 2.0}});
  const json p = m.profile();
  EXPECT_EQ(p["model"], "higa");
  EXPECT_EQ(p["label"], "Higa e_max 0.89, v_c 2 m/s");
  const std::vector<double> v = p["speeds"], e = p["e"];
  ASSERT_EQ(v.size(), e.size());
  ASSERT_EQ(v.size(), 4u * 40 + 1);  // 0.01 .. 100 m/s: 20 v_c = 40 m/s is in
  EXPECT_NEAR(v.front(), 0.01, 1e-15);
  EXPECT_NEAR(v.back(), 100.0, 1e-10);
  for (std::size_t k = 0; k < v.size(); ++k) EXPECT_EQ(e[k], m(v[k]));
}

// A job's profiles: the walls' only where their model differs.
TEST(Restitution, AJobReportsTheWallsProfileOnlyWhereItDiffers) {
  const JobConfig same = parse_job(json::object());
  EXPECT_FALSE(restitution_profiles(same).contains("wall"));
  EXPECT_EQ(restitution_profiles(same)["pair"]["label"], "e = 0.5");
  const JobConfig other = parse_job({{"wall", {{"restitution", {{"model", "constant"}, {"e", 0.3}}}}}});
  EXPECT_EQ(restitution_profiles(other)["wall"]["label"], "e = 0.3");
}
