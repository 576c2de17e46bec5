#pragma once
namespace frazil {
const char* engine_version();
const char* build_info();       // git revision, compiler, build type, flags
const char* engine_commit();    // the git revision alone (short hash; "unknown" outside a checkout)
const char* job_schema_text();  // proto/job.schema.json, embedded at build time
const char* settle_cost_profile_text();  // proto/settle_cost_profile.json, embedded at build time
}  // namespace frazil
