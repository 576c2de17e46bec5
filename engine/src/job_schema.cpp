// Validation of job documents against proto/job.schema.json (valijson), with errors
// turned into one line that names the field.
#include <algorithm>
#include <memory>
#include <regex>

#include <valijson/adapters/nlohmann_json_adapter.hpp>
#include <valijson/schema.hpp>
#include <valijson/schema_parser.hpp>
#include <valijson/validation_results.hpp>
#include <valijson/validator.hpp>

#include "frazil/build_info.hpp"
#include "frazil/job.hpp"

namespace frazil {

namespace {

const nlohmann::json& schema_json() {
  static const nlohmann::json schema = nlohmann::json::parse(job_schema_text());
  return schema;
}

const valijson::Schema& compiled_schema() {
  static const std::unique_ptr<valijson::Schema> schema = [] {
    auto s = std::make_unique<valijson::Schema>();
    valijson::SchemaParser parser;
    valijson::adapters::NlohmannJsonAdapter adapter(schema_json());
    parser.populateSchema(adapter, *s);
    return s;
  }();
  return *schema;
}

// ["<root>", "[material]", "[youngs_modulus]"] -> "material.youngs_modulus"
std::string field_path(const std::vector<std::string>& context) {
  std::string out;
  for (std::size_t k = 1; k < context.size(); ++k) {
    std::string part = context[k];
    if (part.size() >= 2 && part.front() == '[' && part.back() == ']') part = part.substr(1, part.size() - 2);
    const bool index = !part.empty() && std::all_of(part.begin(), part.end(), ::isdigit);
    if (index) out += "[" + part + "]";
    else out += (out.empty() ? "" : ".") + part;
  }
  return out.empty() ? "(document)" : out;
}

const nlohmann::json& resolve(const nlohmann::json& node) {
  if (node.contains("$ref")) {
    const std::string ref = node["$ref"];  // "#/definitions/name"
    return schema_json()["definitions"][ref.substr(ref.rfind('/') + 1)];
  }
  return node;
}

void fill_defaults(const nlohmann::json& schema_node, nlohmann::json& doc) {
  const nlohmann::json& node = resolve(schema_node);
  if (!node.contains("properties") || !doc.is_object()) return;
  for (const auto& [key, sub_raw] : node["properties"].items()) {
    // The wall takes its defaults from the particles' values, not from the schema.
    if (key == "wall") continue;
    const nlohmann::json& sub = resolve(sub_raw);
    if (!doc.contains(key)) {
      if (sub_raw.contains("default")) doc[key] = sub_raw["default"];
      else if (sub.contains("default")) doc[key] = sub["default"];
      else if (sub.contains("properties")) doc[key] = nlohmann::json::object();
      else continue;
    }
    fill_defaults(sub_raw, doc[key]);
  }
}

// The schema node a field path leads to ("restitution.model"), following properties,
// $ref, tuple items and the then-blocks of if/then (a model's own fields); null if none.
const nlohmann::json* schema_node(const nlohmann::json& root, const std::vector<std::string>& context) {
  const nlohmann::json* node = &root;
  for (std::size_t k = 1; k < context.size() && node; ++k) {
    std::string part = context[k];
    if (part.size() >= 2 && part.front() == '[' && part.back() == ']') part = part.substr(1, part.size() - 2);
    const nlohmann::json& n = resolve(*node);
    const nlohmann::json* next = nullptr;
    if (n.contains("properties") && n["properties"].contains(part)) next = &n["properties"][part];
    for (const auto& branch : n.value("allOf", nlohmann::json::array()))
      if (!next && branch.contains("then") && branch["then"].contains("properties") && branch["then"]["properties"].contains(part))
        next = &branch["then"]["properties"][part];
    if (!next && n.contains("items") && !part.empty() && std::all_of(part.begin(), part.end(), ::isdigit)) {
      const auto& items = n["items"];
      const std::size_t i = std::stoul(part);
      next = items.is_array() ? (i < items.size() ? &items[i] : nullptr) : &items;
    }
    node = next;
  }
  return node ? &resolve(*node) : nullptr;
}

// valijson's errors as one JobError naming the field; the deepest error wins.
// The document's value at an error's context (null if none).
nlohmann::json document_value(const nlohmann::json& doc, const std::vector<std::string>& context) {
  const nlohmann::json* node = &doc;
  for (std::size_t k = 1; k < context.size(); ++k) {
    std::string part = context[k];
    if (part.size() >= 2 && part.front() == '[' && part.back() == ']') part = part.substr(1, part.size() - 2);
    if (node->is_object() && node->contains(part)) node = &(*node)[part];
    else if (node->is_array() && !part.empty() && std::all_of(part.begin(), part.end(), ::isdigit) &&
             std::stoul(part) < node->size()) node = &(*node)[std::stoul(part)];
    else return nullptr;
  }
  return *node;
}

[[noreturn]] void throw_best(const valijson::ValidationResults& results, const nlohmann::json& root,
                             const nlohmann::json& document, const std::string& where) {
  valijson::ValidationResults::Error best;
  bool have = false;
  for (const auto& e : results) {
    if (!have || e.context.size() > best.context.size()) {
      best = e;
      have = true;
    }
  }
  std::string field = field_path(best.context);
  std::string why = best.description;
  static const std::regex unknown(
      R"(could not be validated using 'properties' or 'additionalProperties' constraints: '([^']*)')");
  std::smatch m;
  if (std::regex_search(why, m, unknown)) {
    field = (field == "(document)" ? "" : field + ".") + m[1].str();
    why = "unknown field (see proto/job.schema.json for the fields allowed here)";
  } else if (why.find("enum values") != std::string::npos) {
    // Name the values allowed (for restitution.model: the known models, issue 30), as
    // the service's message does.
    const nlohmann::json* node = schema_node(root, best.context);
    if (node && node->contains("enum")) {
      std::string names;
      for (const auto& v : (*node)["enum"]) names += (names.empty() ? "" : ", ") + (v.is_string() ? v.get<std::string>() : v.dump());
      const nlohmann::json given = document_value(document, best.context);
      const std::string shown = given.is_string() ? "'" + given.get<std::string>() + "'" : given.dump();
      why = shown + " is not an allowed value (enum: " + names + ")";
    }
  }
  if (!where.empty()) field = field == "(document)" ? where : where + "." + field;
  throw JobError(field, why);
}

}  // namespace

void validate_against_schema(const nlohmann::json& document) {
  valijson::Validator validator;
  valijson::ValidationResults results;
  valijson::adapters::NlohmannJsonAdapter adapter(document);
  if (validator.validate(compiled_schema(), adapter, &results)) return;
  throw_best(results, schema_json(), document, "");
}

void validate_restitution_against_schema(const nlohmann::json& model, const std::string& where) {
  // The restitution block alone, its references resolved against the job schema's.
  static const nlohmann::json root = {{"definitions", schema_json()["definitions"]},
                                      {"$ref", "#/definitions/restitution"}};
  static const std::unique_ptr<valijson::Schema> schema = [] {
    auto s = std::make_unique<valijson::Schema>();
    valijson::SchemaParser parser;
    valijson::adapters::NlohmannJsonAdapter adapter(root);
    parser.populateSchema(adapter, *s);
    return s;
  }();
  valijson::Validator validator;
  valijson::ValidationResults results;
  valijson::adapters::NlohmannJsonAdapter adapter(model);
  if (validator.validate(*schema, adapter, &results)) return;
  throw_best(results, root, model, where);
}

nlohmann::json with_schema_defaults(const nlohmann::json& document) {
  nlohmann::json doc = document;
  fill_defaults(schema_json(), doc);
  return doc;
}

}  // namespace frazil
