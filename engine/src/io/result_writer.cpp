#include "frazil/io/result_writer.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <filesystem>

#include <hdf5.h>
#include <hdf5_hl.h>

#include "frazil/build_info.hpp"
#include "frazil/io/h5_file.hpp"

namespace fs = std::filesystem;

namespace frazil {

void Series::append(const Diagnostics& d) {
  if (names.empty()) {
    for (const auto& [k, v] : d.values) names.push_back(k);
    columns.resize(names.size());
  }
  for (std::size_t k = 0; k < names.size(); ++k) columns[k].push_back(d.values[k].second);
  impacts.push_back(d.impacts);
}

void Series::truncate_after(double last_step) {
  if (names.empty()) return;
  const auto& steps = columns[1];  // "step" is the second diagnostic
  std::size_t keep = 0;
  while (keep < steps.size() && steps[keep] <= last_step) ++keep;
  for (auto& c : columns) c.resize(keep);
  impacts.resize(std::min(impacts.size(), keep));
}

void write_impacts(hid_t file, const Series& series) {
  const std::size_t w = series.impacts.size();
  h5::Handle g = h5::create_group(file, "impacts");
  h5::set_attr(g, "definition", std::string("proto/impacts.json"));
  h5::set_attr(g, "format_version", std::int64_t{1});
  h5::set_attr(g, "speed_unit", std::string("m/s"));
  h5::set_attr(g, "restitution_unit", std::string("1"));
  h5::set_attr(g, "speed_quantity", std::string("normal approach speed |v_n| at first touch"));
  h5::set_attr(g, "restitution_quantity", std::string("e chosen by the restitution model at first touch"));
  h5::set_attr(g, "window", std::string("row at time t: contacts first touched in (t_prev, t]"));
  const auto& se = impact_speed_edges();
  const auto& re = impact_restitution_edges();
  h5::set_attr(g, "speed_edges", std::vector<double>(se.begin(), se.end()));
  h5::set_attr(g, "restitution_edges", std::vector<double>(re.begin(), re.end()));
  // The window ends: the series' times (the rows are the series' rows).
  std::vector<double> time(w, 0.0);
  const auto t = std::find(series.names.begin(), series.names.end(), "time");
  if (t != series.names.end()) {
    const std::vector<double>& col = series.columns[static_cast<std::size_t>(t - series.names.begin())];
    for (std::size_t r = 0; r < w && r < col.size(); ++r) time[r] = col[r];
  }
  h5::write(g, "time", time);
  for (int k = 0; k < kImpactKinds; ++k) {
    h5::Handle kg = h5::create_group(g, kImpactKindNames[k]);
    std::vector<std::uint64_t> speed(w * kImpactSpeedColumns), rest(w * kImpactRestitutionBins);
    for (std::size_t r = 0; r < w; ++r) {
      const ImpactCounts& c = series.impacts[r];
      std::copy(c.speed[k].begin(), c.speed[k].end(), speed.begin() + r * kImpactSpeedColumns);
      std::copy(c.restitution[k].begin(), c.restitution[k].end(), rest.begin() + r * kImpactRestitutionBins);
    }
    h5::write(kg, "speed", speed, {w, static_cast<hsize_t>(kImpactSpeedColumns)});
    h5::write(kg, "restitution", rest, {w, static_cast<hsize_t>(kImpactRestitutionBins)});
  }
  // time as the coordinate of the counts (netCDF readers), as for /series.
  h5::Handle ts(H5Dopen2(g, "time", H5P_DEFAULT), H5Dclose);
  if (ts < 0 || H5DSset_scale(ts, "time") < 0) throw h5::Error("HDF5: cannot make /impacts/time a dimension scale");
  for (int k = 0; k < kImpactKinds; ++k)
    for (const char* q : {"speed", "restitution"}) {
      const std::string name = std::string(kImpactKindNames[k]) + "/" + q;
      h5::Handle set(H5Dopen2(g, name.c_str(), H5P_DEFAULT), H5Dclose);
      if (set < 0 || H5DSattach_scale(set, ts, 0) < 0)
        throw h5::Error("HDF5: cannot attach the time scale to /impacts/" + name);
    }
}

void read_impacts(hid_t file, Series& series) {
  const std::size_t rows = series.rows();
  series.impacts.assign(rows, ImpactCounts{});
  if (!h5::exists(file, "impacts")) return;
  h5::Handle g = h5::open_group(file, "impacts");
  for (int k = 0; k < kImpactKinds; ++k) {
    const std::string kind = kImpactKindNames[k];
    std::vector<hsize_t> ds, dr;
    const std::vector<std::uint64_t> speed = h5::read_u64(g, kind + "/speed", &ds);
    const std::vector<std::uint64_t> rest = h5::read_u64(g, kind + "/restitution", &dr);
    if (ds.size() != 2 || dr.size() != 2 || ds[0] != rows || dr[0] != rows ||
        ds[1] != static_cast<hsize_t>(kImpactSpeedColumns) || dr[1] != static_cast<hsize_t>(kImpactRestitutionBins))
      throw h5::Error("/impacts/" + kind + ": not one row of " + std::to_string(kImpactSpeedColumns) + " and " +
                      std::to_string(kImpactRestitutionBins) + " counts per series row");
    for (std::size_t r = 0; r < rows; ++r) {
      ImpactCounts& c = series.impacts[r];
      std::copy(speed.begin() + r * kImpactSpeedColumns, speed.begin() + (r + 1) * kImpactSpeedColumns,
                c.speed[k].begin());
      std::copy(rest.begin() + r * kImpactRestitutionBins, rest.begin() + (r + 1) * kImpactRestitutionBins,
                c.restitution[k].begin());
    }
  }
}

ResultWriter::ResultWriter(std::string out_dir, const JobConfig& job) : out_dir_(std::move(out_dir)), job_(job) {
  fs::create_directories(out_dir_ + "/snapshots");
}

std::string ResultWriter::snapshot_name(std::int64_t step) {
  char name[64];
  std::snprintf(name, sizeof name, "snapshots/step_%012lld.h5", static_cast<long long>(step));
  return name;
}

std::string ResultWriter::snapshot_path(std::int64_t step) const { return out_dir_ + "/" + snapshot_name(step); }

void ResultWriter::write_snapshot(const Simulation& sim) {
  const ParticleState& s = sim.state();
  const std::size_t n = s.size();
  const std::vector<double> x = sim.by_id(s.x), y = sim.by_id(s.y), z = sim.by_id(s.z);
  const std::vector<double> vx = sim.by_id(s.vx), vy = sim.by_id(s.vy), vz = sim.by_id(s.vz);
  const std::vector<double> wx = sim.by_id(s.wx), wy = sim.by_id(s.wy), wz = sim.by_id(s.wz);
  std::vector<double> pos(3 * n), vel(3 * n), ang(3 * n);
  const Domain& dom = sim.config().domain;
  for (std::size_t i = 0; i < n; ++i) {
    // Positions wrapped into the periodic box, so pictures show one box.
    double xi = x[i], yi = y[i];
    if (dom.sides == Sides::periodic) {
      xi -= dom.size_x * std::floor(xi / dom.size_x);
      yi -= dom.size_y * std::floor(yi / dom.size_y);
    }
    pos[3 * i] = xi; pos[3 * i + 1] = yi; pos[3 * i + 2] = z[i];
    vel[3 * i] = vx[i]; vel[3 * i + 1] = vy[i]; vel[3 * i + 2] = vz[i];
    ang[3 * i] = wx[i]; ang[3 * i + 1] = wy[i]; ang[3 * i + 2] = wz[i];
  }
  const std::string path = snapshot_path(sim.step_index());
  const std::string tmp = path + ".tmp";
  {
    h5::Handle f = h5::create_file(tmp);
    const hsize_t n3[2] = {n, 3};
    h5::write(f, "positions", pos, {n3[0], n3[1]});
    h5::write(f, "velocities", vel, {n3[0], n3[1]});
    h5::write(f, "angular_velocities", ang, {n3[0], n3[1]});
    h5::write(f, "radii", sim.by_id(s.radius));
    h5::set_attr(f, "step", static_cast<std::int64_t>(sim.step_index()));
    h5::set_attr(f, "time", sim.time());
  }
  h5::replace_atomically(tmp, path);
}

void ResultWriter::discard_snapshots_after(std::int64_t step) {
  for (const auto& entry : fs::directory_iterator(out_dir_ + "/snapshots")) {
    const std::string name = entry.path().filename().string();
    long long k = -1;
    if (std::sscanf(name.c_str(), "step_%lld.h5", &k) == 1 && (k > step || name.ends_with(".tmp")))
      fs::remove(entry.path());
  }
}

// /series/time becomes an HDF5 dimension scale attached to dimension 0 of every other
// series, so netCDF readers (xarray with h5netcdf) take time as the coordinate of all of
// them; h5py and the rest read the datasets as before.
static void attach_time_scale(hid_t series_group, const std::vector<std::string>& names) {
  if (std::find(names.begin(), names.end(), "time") == names.end()) return;
  h5::Handle time(H5Dopen2(series_group, "time", H5P_DEFAULT), H5Dclose);
  if (time < 0 || H5DSset_scale(time, "time") < 0) throw h5::Error("HDF5: cannot make /series/time a dimension scale");
  for (const std::string& name : names) {
    if (name == "time") continue;
    h5::Handle set(H5Dopen2(series_group, name.c_str(), H5P_DEFAULT), H5Dclose);
    if (set < 0 || H5DSattach_scale(set, time, 0) < 0)
      throw h5::Error("HDF5: cannot attach the time scale to /series/" + name);
  }
}

void ResultWriter::finish(const Series& series, const Simulation& sim, double wall_seconds, const Provenance& provenance) {
  const std::string path = result_path(), tmp = path + ".tmp";
  std::vector<std::string> snaps;
  for (const auto& entry : fs::directory_iterator(out_dir_ + "/snapshots"))
    if (entry.path().extension() == ".h5") snaps.push_back(entry.path().string());
  std::sort(snaps.begin(), snaps.end());
  {
    h5::Handle f = h5::create_file(tmp);
    h5::set_attr(f, "format", std::string("frazil-result"));
    h5::set_attr(f, "format_version", std::int64_t{1});
    h5::set_attr(f, "engine_version", std::string(engine_version()));
    h5::set_attr(f, "build_info", std::string(build_info()));
    h5::set_attr(f, "job", job_.document.dump());
    h5::set_attr(f, "job_name", job_.name);
    h5::set_attr(f, "particles", static_cast<std::int64_t>(sim.state().size()));
    h5::set_attr(f, "dt", job_.sim.dt);
    h5::set_attr(f, "steps", static_cast<std::int64_t>(sim.step_index()));
    h5::set_attr(f, "wall_seconds", provenance.segments.empty() ? wall_seconds : provenance.wall_seconds());
    if (!provenance.segments.empty()) {
      // Issue 29: who ran it and how, every segment (provenance), and the one that
      // finished it as plain attributes for a quick look (h5dump -A, h5py attrs).
      const RunSegment& last = provenance.segments.back();
      h5::set_attr(f, "provenance", provenance.dump());
      h5::set_attr(f, "simd_path", last.simd);
      h5::set_attr(f, "threads", static_cast<std::int64_t>(last.threads));
      h5::set_attr(f, "host", last.host);
      h5::set_attr(f, "worker_id", last.worker_id);
      h5::set_attr(f, "segments", static_cast<std::int64_t>(provenance.segments.size()));
    }
    h5::set_attr(f, "neighbor_rebuilds", static_cast<std::int64_t>(sim.rebuilds()));
    const std::time_t now = std::time(nullptr);
    char stamp[32];
    std::strftime(stamp, sizeof stamp, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
    h5::set_attr(f, "created", std::string(stamp));
    h5::Handle g = h5::create_group(f, "series");
    for (std::size_t k = 0; k < series.names.size(); ++k) h5::write(g, series.names[k], series.columns[k], {}, true);
    attach_time_scale(g, series.names);
    write_impacts(f, series);
    h5::Handle sg = h5::create_group(f, "snapshots");
    for (const std::string& sp : snaps) {
      h5::Handle src = h5::open_file(sp);
      const std::int64_t step = h5::attr_int(src, "step");
      const std::string name = std::to_string(step);
      if (H5Ocopy(src, ".", sg, name.c_str(), H5P_DEFAULT, H5P_DEFAULT) < 0)
        throw h5::Error("HDF5: cannot copy snapshot " + sp);
    }
  }
  h5::replace_atomically(tmp, path);
  write_xdmf(path, out_dir_ + "/result.xdmf");
  // The snapshots now live in result.h5.
  fs::remove_all(out_dir_ + "/snapshots");
}

void write_xdmf(const std::string& h5_path, const std::string& xdmf_path) {
  h5::Handle f = h5::open_file(h5_path);
  h5::Handle sg = h5::open_group(f, "snapshots");
  std::vector<std::string> steps = h5::list(sg);
  std::sort(steps.begin(), steps.end(), [](const std::string& a, const std::string& b) { return std::stoll(a) < std::stoll(b); });
  const std::string file = fs::path(h5_path).filename().string();
  std::string out = "<?xml version=\"1.0\" ?>\n<Xdmf Version=\"3.0\">\n <Domain>\n  <Grid Name=\"particles\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
  for (const std::string& step : steps) {
    h5::Handle g = h5::open_group(sg, step);
    const double t = h5::attr_double(g, "time");
    std::vector<hsize_t> dims;
    h5::read_doubles(g, "radii", &dims);
    const std::string n = std::to_string(dims[0]);
    const std::string base = file + ":/snapshots/" + step + "/";
    char tbuf[64];
    std::snprintf(tbuf, sizeof tbuf, "%.9g", t);
    out += "   <Grid Name=\"step " + step + "\" GridType=\"Uniform\">\n";
    out += "    <Time Value=\"" + std::string(tbuf) + "\"/>\n";
    out += "    <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"" + n + "\"/>\n";
    out += "    <Geometry GeometryType=\"XYZ\"><DataItem Dimensions=\"" + n + " 3\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">" + base + "positions</DataItem></Geometry>\n";
    for (const char* a : {"velocities", "angular_velocities"})
      out += "    <Attribute Name=\"" + std::string(a) + "\" AttributeType=\"Vector\" Center=\"Node\"><DataItem Dimensions=\"" + n + " 3\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">" + base + a + "</DataItem></Attribute>\n";
    out += "    <Attribute Name=\"radius\" AttributeType=\"Scalar\" Center=\"Node\"><DataItem Dimensions=\"" + n + "\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">" + base + "radii</DataItem></Attribute>\n";
    out += "   </Grid>\n";
  }
  out += "  </Grid>\n </Domain>\n</Xdmf>\n";
  const std::string tmp = xdmf_path + ".tmp";
  FILE* fp = std::fopen(tmp.c_str(), "w");
  if (!fp) throw h5::Error("cannot write " + xdmf_path);
  std::fwrite(out.data(), 1, out.size(), fp);
  std::fclose(fp);
  fs::rename(tmp, xdmf_path);
}

}  // namespace frazil
