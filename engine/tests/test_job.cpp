// The job document contract: proto/examples (valid ones accepted, invalid ones rejected
// naming the stated field), schema defaults, and the CLI's bad-input behaviour.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>

#include "frazil/insertion.hpp"
#include "frazil/job.hpp"

namespace fs = std::filesystem;
using namespace frazil;

namespace {
const std::string kProto = FRAZIL_PROTO_DIR;

nlohmann::json load(const std::string& path) {
  std::ifstream in(path);
  return nlohmann::json::parse(in);
}

// Parse plus the particle checks: what `frazil-engine run` does before writing anything.
void full_check(const nlohmann::json& doc) {
  const JobConfig job = parse_job(doc);
  check_particles(job, insert_particles(job));
}

std::string run_capture(const std::string& cmd, int& status) {
  std::string out;
  FILE* p = popen((cmd + " 2>&1").c_str(), "r");
  char buf[4096];
  while (fgets(buf, sizeof buf, p)) out += buf;
  status = WEXITSTATUS(pclose(p));
  return out;
}
}  // namespace

TEST(Job, ValidExamplesAreAccepted) {
  int count = 0;
  for (const auto& entry : fs::directory_iterator(kProto + "/examples/valid")) {
    SCOPED_TRACE(entry.path().string());
    EXPECT_NO_THROW(full_check(load(entry.path())));
    ++count;
  }
  EXPECT_GE(count, 4);
}

TEST(Job, InvalidExamplesFailWithTheirStatedError) {
  const nlohmann::json expected = load(kProto + "/examples/invalid/expected_errors.json");
  int count = 0;
  for (const auto& entry : fs::directory_iterator(kProto + "/examples/invalid")) {
    const std::string name = entry.path().filename().string();
    if (name == "expected_errors.json") continue;
    SCOPED_TRACE(name);
    ASSERT_TRUE(expected.contains(name)) << "no expected error listed for " << name;
    const std::string field = expected[name]["field"], phrase = expected[name]["contains"];
    try {
      full_check(load(entry.path()));
      ADD_FAILURE() << "accepted an invalid job";
    } catch (const JobError& e) {
      EXPECT_EQ(e.field(), field) << e.what();
      EXPECT_NE(std::string(e.what()).find(phrase), std::string::npos) << e.what();
    }
    ++count;
  }
  EXPECT_EQ(count + 1, static_cast<int>(expected.size()));  // + the $comment
}

TEST(Job, CliRejectsBadInputWithOneLineAndWritesNothing) {
  const std::string bin = FRAZIL_ENGINE_BIN;
  for (const char* name : {"negative_modulus.json", "dt_too_large.json", "unknown_field.json"}) {
    const fs::path out = fs::temp_directory_path() / ("frazil-bad-" + std::string(name));
    fs::remove_all(out);
    int status = 0;
    const std::string text =
        run_capture(bin + " run " + kProto + "/examples/invalid/" + name + " --out " + out.string(), status);
    EXPECT_EQ(status, 2) << text;
    EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 1) << text;
    EXPECT_EQ(text.rfind("error: ", 0), 0u) << text;
    EXPECT_FALSE(fs::exists(out)) << "output written for a rejected job";
  }
  int status = 0;
  run_capture(bin + " run /nonexistent/job.json --out /tmp/frazil-x", status);
  EXPECT_EQ(status, 2);
  const std::string broken = (fs::temp_directory_path() / "frazil-broken.json").string();
  std::ofstream(broken) << "{\"time\": ";
  const std::string text = run_capture(bin + " validate " + broken, status);
  EXPECT_EQ(status, 2);
  EXPECT_NE(text.find("not valid JSON"), std::string::npos) << text;
}

TEST(Job, EveryDefaultComesFromTheSchema) {
  const nlohmann::json schema = load(kProto + "/job.schema.json");
  const nlohmann::json doc = parse_job(nlohmann::json::object()).document;
  // Walk the top-level objects: each property with a "default" is in the document with it.
  int checked = 0;
  for (const auto& [section, sub] : schema["properties"].items()) {
    if (!sub.contains("properties")) continue;
    for (const auto& [key, prop] : sub["properties"].items()) {
      if (!prop.contains("default")) continue;
      EXPECT_EQ(doc[section][key], prop["default"]) << section << "." << key;
      ++checked;
    }
  }
  for (const auto& [key, prop] : schema["definitions"]["material"]["properties"].items()) {
    EXPECT_EQ(doc["material"][key], prop["default"]) << "material." << key;
    ++checked;
  }
  EXPECT_GT(checked, 15);
  // The seed's reduced case: 8,000 particles of ice at e = 0.5 with friction.
  const JobConfig job = parse_job(nlohmann::json::object());
  EXPECT_EQ(job.insertion.count, 8000);
  EXPECT_EQ(job.sim.particle_restitution.model(), "constant");
  EXPECT_EQ(job.sim.particle_restitution(1.0), 0.5);
  EXPECT_EQ(job.sim.particle_material.friction, 0.3);
  EXPECT_EQ(job.total_steps(), 100000);
}
