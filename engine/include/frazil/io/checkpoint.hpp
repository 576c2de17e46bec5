#pragma once
// Checkpoints: the complete state of a run (particles in their current order, reference
// positions, pair and wall lists with contact history, energy ledger, series so far),
// enough to continue bitwise as if never stopped. Written to a temporary file and renamed,
// so the last complete checkpoint survives a crash at any moment.
#include <string>

#include "frazil/io/result_writer.hpp"
#include "frazil/simulation.hpp"

namespace frazil {

struct Checkpoint {
  std::string job_document;  // normalized job JSON
  Simulation::Snapshot snapshot;
  Series series;
  bool finished = false;
  Provenance provenance;     // the segments that ran it so far (none: an older engine's)
};

void write_checkpoint(const std::string& path, const JobConfig& job, const Simulation& sim,
                      const Series& series, bool finished, const Provenance& provenance = {});
Checkpoint read_checkpoint(const std::string& path);

}  // namespace frazil
