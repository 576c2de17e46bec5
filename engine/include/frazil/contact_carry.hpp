#pragma once
// A run that starts from another run's checkpoint (a branch: insertion from_job through
// the service, or insertion.path naming a checkpoint.h5): which contacts keep their
// history (docs/job-reference.md, "From a settled bed").
//
// A contact's history is what its model made of it: the damping coefficient chosen at
// first touch from e(v0) (the restitution model; the material through m* and K; the
// damping law, physics.md sections 2-3), the Mindlin spring (the tangential model, the
// friction coefficient and the shear modulus, section 4) and the previous overlap and
// force that book its energy. It carries into the new run where none of that changed.
// Elsewhere the contact starts fresh at t = 0, as in a packing: e chosen then from its
// normal speed, no tangential spring, and counted in the first impact window.
#include <hdf5.h>

#include <string>

#include <nlohmann/json.hpp>

#include "frazil/job.hpp"
#include "frazil/neighbor/pair_list.hpp"

namespace frazil {

// Contacts with history, by the initial particles' indices (ParticleInit order, i.e. id).
struct CarriedContacts {
  PairList pairs;
  WallList walls;
};

// Which kinds of contact carry their history from `parent` to `child` (both filled job
// documents): particle pairs when material, restitution and contact are unchanged; wall
// contacts when material, wall and contact are.
struct CarryRule {
  bool pairs = false, walls = false;
};
CarryRule carry_rule(const nlohmann::json& parent, const nlohmann::json& child);

// True for an HDF5 file that is a Frazil checkpoint (its attribute format).
bool is_checkpoint_file(hid_t file);

// The particles of a checkpoint in id order, with the contacts that carry by carry_rule
// (the checkpoint's own job document against `job`'s). Throws JobError on `field`.
ParticleInit particles_from_checkpoint(const std::string& path, const JobConfig& job, const std::string& field);

}  // namespace frazil
