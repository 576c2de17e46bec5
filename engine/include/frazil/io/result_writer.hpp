#pragma once
// Results of a run: diagnostics series, snapshots and the final result.h5 (docs/hdf5-layout.md).
// Crash safety: snapshots go to their own files under DIR/snapshots/ (written under a
// temporary name, then renamed), the series travel in each checkpoint, and result.h5 is
// assembled at the end, again under a temporary name and renamed into place.
#include <hdf5.h>

#include <string>
#include <vector>

#include "frazil/io/provenance.hpp"
#include "frazil/job.hpp"
#include "frazil/simulation.hpp"

namespace frazil {

struct Series {
  std::vector<std::string> names;
  std::vector<std::vector<double>> columns;
  // The impact statistics of each row's window (proto/impacts.json), one per row.
  std::vector<ImpactCounts> impacts;
  void append(const Diagnostics& d);
  std::size_t rows() const { return columns.empty() ? 0 : columns[0].size(); }
  // Keeps the rows whose step is <= last_step.
  void truncate_after(double last_step);
};

// The series' impact statistics as the group /impacts of a result or checkpoint file
// (docs/engine.md): time [W] (a dimension scale) and {pair,wall}/{speed,restitution}
// uint64 [W, columns], with the edges and units as attributes.
void write_impacts(hid_t file, const Series& series);
// Reads them back into series.impacts; a file without /impacts (an engine from before
// impact statistics) gives zero rows for the rows it has.
void read_impacts(hid_t file, Series& series);

class ResultWriter {
 public:
  ResultWriter(std::string out_dir, const JobConfig& job);
  void write_snapshot(const Simulation& sim);
  // Drops snapshot files past `step` (a resumed run writes them again).
  void discard_snapshots_after(std::int64_t step);
  // result.h5 (with every snapshot and the series) and result.xdmf. With a provenance,
  // wall_seconds is every segment's together and the last segment says who finished it.
  void finish(const Series& series, const Simulation& sim, double wall_seconds, const Provenance& provenance = {});
  std::string result_path() const { return out_dir_ + "/result.h5"; }
  // The snapshot of a step, relative to the run's folder: snapshots/step_NNNNNNNNNNNN.h5.
  static std::string snapshot_name(std::int64_t step);

 private:
  std::string snapshot_path(std::int64_t step) const;
  std::string out_dir_;
  const JobConfig& job_;
};

void write_xdmf(const std::string& h5_path, const std::string& xdmf_path);

}  // namespace frazil
