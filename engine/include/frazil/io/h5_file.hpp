#pragma once
// A thin RAII layer over the HDF5 C API: files, groups, datasets and attributes, with
// errors as exceptions (HDF5's own error printing is switched off).
#include <hdf5.h>

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace frazil::h5 {

struct Error : std::runtime_error {
  using std::runtime_error::runtime_error;
};

class Handle {
 public:
  Handle() = default;
  explicit Handle(hid_t id, herr_t (*close)(hid_t)) : id_(id), close_(close) {}
  Handle(Handle&& o) noexcept : id_(o.id_), close_(o.close_) { o.id_ = -1; }
  Handle& operator=(Handle&& o) noexcept;
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  ~Handle();
  hid_t id() const { return id_; }
  operator hid_t() const { return id_; }

 private:
  hid_t id_ = -1;
  herr_t (*close_)(hid_t) = nullptr;
};

Handle create_file(const std::string& path);  // truncates
Handle open_file(const std::string& path, bool writable = false);
Handle create_group(hid_t loc, const std::string& name);
Handle open_group(hid_t loc, const std::string& name);
bool exists(hid_t loc, const std::string& name);
std::vector<std::string> list(hid_t group);

// Datasets of doubles, uint32, int64 or uint8; dims empty means one-dimensional of data.size().
void write(hid_t loc, const std::string& name, const std::vector<double>& data, std::vector<hsize_t> dims = {},
           bool extendable = false);
void write(hid_t loc, const std::string& name, const std::vector<float>& data, std::vector<hsize_t> dims = {});
void write(hid_t loc, const std::string& name, const std::vector<std::uint32_t>& data);
void write(hid_t loc, const std::string& name, const std::vector<std::uint8_t>& data);
void write(hid_t loc, const std::string& name, const std::vector<std::int64_t>& data);
void write(hid_t loc, const std::string& name, const std::vector<std::uint64_t>& data, std::vector<hsize_t> dims = {});
// The shape of a dataset that is stored in this file itself: a hard link, no external
// raw-data files, not a virtual dataset (each of those reads another file, which an input
// must never do: issue 15, finding 4). Throws Error naming what is wrong.
std::vector<hsize_t> local_dataset_dims(hid_t loc, const std::string& name);
std::vector<double> read_doubles(hid_t loc, const std::string& name, std::vector<hsize_t>* dims = nullptr);
std::vector<std::uint32_t> read_u32(hid_t loc, const std::string& name);
std::vector<std::uint8_t> read_u8(hid_t loc, const std::string& name);
std::vector<std::int64_t> read_i64(hid_t loc, const std::string& name);
std::vector<std::uint64_t> read_u64(hid_t loc, const std::string& name, std::vector<hsize_t>* dims = nullptr);

void set_attr(hid_t loc, const std::string& name, const std::string& value);
void set_attr(hid_t loc, const std::string& name, double value);
void set_attr(hid_t loc, const std::string& name, std::int64_t value);
void set_attr(hid_t loc, const std::string& name, const std::vector<double>& values);  // 1-D array
std::string attr_string(hid_t loc, const std::string& name);
double attr_double(hid_t loc, const std::string& name);
std::int64_t attr_int(hid_t loc, const std::string& name);

// Writes a file under a temporary name, flushes it to disk, then renames it into place,
// so readers (and a crash) see either the old file or the complete new one.
void replace_atomically(const std::string& tmp_path, const std::string& final_path);

}  // namespace frazil::h5
