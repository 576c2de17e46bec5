#include "frazil/io/h5_file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>

namespace frazil::h5 {

namespace {
struct Silence {
  Silence() { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); }
} silence;

hid_t check(hid_t id, const std::string& what) {
  if (id < 0) throw Error("HDF5: cannot " + what);
  return id;
}
void check_status(herr_t s, const std::string& what) {
  if (s < 0) throw Error("HDF5: cannot " + what);
}

template <class T>
void write_typed(hid_t loc, const std::string& name, const T* data, std::size_t size, hid_t type,
                 std::vector<hsize_t> dims, bool extendable) {
  if (dims.empty()) dims = {static_cast<hsize_t>(size)};
  std::vector<hsize_t> maxdims = dims;
  Handle plist(check(H5Pcreate(H5P_DATASET_CREATE), "create a property list"), H5Pclose);
  if (extendable) {
    maxdims[0] = H5S_UNLIMITED;
    std::vector<hsize_t> chunk = dims;
    chunk[0] = std::max<hsize_t>(1, std::min<hsize_t>(dims[0], 4096));
    check_status(H5Pset_chunk(plist, static_cast<int>(chunk.size()), chunk.data()), "set chunking");
  }
  Handle space(check(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), maxdims.data()), "create a dataspace"), H5Sclose);
  Handle set(check(H5Dcreate2(loc, name.c_str(), type, space, H5P_DEFAULT, plist, H5P_DEFAULT), "create dataset " + name), H5Dclose);
  if (size > 0) check_status(H5Dwrite(set, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data), "write dataset " + name);
}

template <class T>
std::vector<T> read_typed(hid_t loc, const std::string& name, hid_t type, std::vector<hsize_t>* dims_out) {
  Handle set(check(H5Dopen2(loc, name.c_str(), H5P_DEFAULT), "open dataset '" + name + "'"), H5Dclose);
  Handle space(check(H5Dget_space(set), "get a dataspace"), H5Sclose);
  const int rank = H5Sget_simple_extent_ndims(space);
  std::vector<hsize_t> dims(std::max(rank, 0));
  H5Sget_simple_extent_dims(space, dims.data(), nullptr);
  hsize_t total = 1;
  for (hsize_t d : dims) total *= d;
  std::vector<T> out(total);
  if (total > 0) check_status(H5Dread(set, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()), "read dataset " + name);
  if (dims_out) *dims_out = dims;
  return out;
}

Handle attr_space() { return Handle(check(H5Screate(H5S_SCALAR), "create a dataspace"), H5Sclose); }

void replace_attr(hid_t loc, const std::string& name) {
  if (H5Aexists(loc, name.c_str()) > 0) H5Adelete(loc, name.c_str());
}
}  // namespace

Handle& Handle::operator=(Handle&& o) noexcept {
  if (this != &o) {
    if (id_ >= 0 && close_) close_(id_);
    id_ = o.id_;
    close_ = o.close_;
    o.id_ = -1;
  }
  return *this;
}
Handle::~Handle() {
  if (id_ >= 0 && close_) close_(id_);
}

Handle create_file(const std::string& path) {
  return Handle(check(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), "create file " + path), H5Fclose);
}
Handle open_file(const std::string& path, bool writable) {
  return Handle(check(H5Fopen(path.c_str(), writable ? H5F_ACC_RDWR : H5F_ACC_RDONLY, H5P_DEFAULT), "open file " + path), H5Fclose);
}
Handle create_group(hid_t loc, const std::string& name) {
  return Handle(check(H5Gcreate2(loc, name.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), "create group " + name), H5Gclose);
}
Handle open_group(hid_t loc, const std::string& name) {
  return Handle(check(H5Gopen2(loc, name.c_str(), H5P_DEFAULT), "open group " + name), H5Gclose);
}
bool exists(hid_t loc, const std::string& name) { return H5Lexists(loc, name.c_str(), H5P_DEFAULT) > 0; }

std::vector<std::string> list(hid_t group) {
  std::vector<std::string> names;
  H5Literate(group, H5_INDEX_NAME, H5_ITER_INC, nullptr,
              [](hid_t, const char* name, const H5L_info_t*, void* out) -> herr_t {
                static_cast<std::vector<std::string>*>(out)->push_back(name);
                return 0;
              },
              &names);
  return names;
}

void write(hid_t loc, const std::string& name, const std::vector<double>& data, std::vector<hsize_t> dims, bool extendable) {
  write_typed(loc, name, data.data(), data.size(), H5T_NATIVE_DOUBLE, std::move(dims), extendable);
}
void write(hid_t loc, const std::string& name, const std::vector<float>& data, std::vector<hsize_t> dims) {
  write_typed(loc, name, data.data(), data.size(), H5T_NATIVE_FLOAT, std::move(dims), false);
}
void write(hid_t loc, const std::string& name, const std::vector<std::uint32_t>& data) {
  write_typed(loc, name, data.data(), data.size(), H5T_NATIVE_UINT32, {}, false);
}
void write(hid_t loc, const std::string& name, const std::vector<std::uint8_t>& data) {
  write_typed(loc, name, data.data(), data.size(), H5T_NATIVE_UINT8, {}, false);
}
void write(hid_t loc, const std::string& name, const std::vector<std::int64_t>& data) {
  write_typed(loc, name, data.data(), data.size(), H5T_NATIVE_INT64, {}, false);
}
void write(hid_t loc, const std::string& name, const std::vector<std::uint64_t>& data, std::vector<hsize_t> dims) {
  write_typed(loc, name, data.data(), data.size(), H5T_NATIVE_UINT64, std::move(dims), false);
}
std::vector<hsize_t> local_dataset_dims(hid_t loc, const std::string& name) {
  H5L_info_t link;
  check_status(H5Lget_info(loc, name.c_str(), &link, H5P_DEFAULT), "look up " + name);
  if (link.type != H5L_TYPE_HARD) throw Error("'" + name + "' is a soft or external link; store the data in the file itself");
  Handle ds(check(H5Dopen2(loc, name.c_str(), H5P_DEFAULT), "open dataset " + name), H5Dclose);
  Handle dcpl(check(H5Dget_create_plist(ds), "read the layout of " + name), H5Pclose);
  if (H5Pget_layout(dcpl) == H5D_VIRTUAL) throw Error("'" + name + "' is a virtual dataset; store the data in the file itself");
  if (H5Pget_external_count(dcpl) != 0) throw Error("'" + name + "' keeps its data in external files; store it in the file itself");
  Handle space(check(H5Dget_space(ds), "read the shape of " + name), H5Sclose);
  const int rank = H5Sget_simple_extent_ndims(space);
  if (rank < 0) throw Error("cannot read the shape of " + name);
  std::vector<hsize_t> dims(static_cast<std::size_t>(rank));
  H5Sget_simple_extent_dims(space, dims.data(), nullptr);
  return dims;
}

std::vector<double> read_doubles(hid_t loc, const std::string& name, std::vector<hsize_t>* dims) {
  return read_typed<double>(loc, name, H5T_NATIVE_DOUBLE, dims);
}
std::vector<std::uint32_t> read_u32(hid_t loc, const std::string& name) {
  return read_typed<std::uint32_t>(loc, name, H5T_NATIVE_UINT32, nullptr);
}
std::vector<std::uint8_t> read_u8(hid_t loc, const std::string& name) {
  return read_typed<std::uint8_t>(loc, name, H5T_NATIVE_UINT8, nullptr);
}
std::vector<std::int64_t> read_i64(hid_t loc, const std::string& name) {
  return read_typed<std::int64_t>(loc, name, H5T_NATIVE_INT64, nullptr);
}
std::vector<std::uint64_t> read_u64(hid_t loc, const std::string& name, std::vector<hsize_t>* dims) {
  return read_typed<std::uint64_t>(loc, name, H5T_NATIVE_UINT64, dims);
}

void set_attr(hid_t loc, const std::string& name, const std::string& value) {
  replace_attr(loc, name);
  Handle type(check(H5Tcopy(H5T_C_S1), "copy a type"), H5Tclose);
  H5Tset_size(type, std::max<std::size_t>(1, value.size()));
  H5Tset_cset(type, H5T_CSET_UTF8);
  Handle space = attr_space();
  Handle a(check(H5Acreate2(loc, name.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT), "create attribute " + name), H5Aclose);
  check_status(H5Awrite(a, type, value.empty() ? "" : value.data()), "write attribute " + name);
}
void set_attr(hid_t loc, const std::string& name, double value) {
  replace_attr(loc, name);
  Handle space = attr_space();
  Handle a(check(H5Acreate2(loc, name.c_str(), H5T_NATIVE_DOUBLE, space, H5P_DEFAULT, H5P_DEFAULT), "create attribute " + name), H5Aclose);
  check_status(H5Awrite(a, H5T_NATIVE_DOUBLE, &value), "write attribute " + name);
}
void set_attr(hid_t loc, const std::string& name, std::int64_t value) {
  replace_attr(loc, name);
  Handle space = attr_space();
  Handle a(check(H5Acreate2(loc, name.c_str(), H5T_NATIVE_INT64, space, H5P_DEFAULT, H5P_DEFAULT), "create attribute " + name), H5Aclose);
  check_status(H5Awrite(a, H5T_NATIVE_INT64, &value), "write attribute " + name);
}
void set_attr(hid_t loc, const std::string& name, const std::vector<double>& values) {
  replace_attr(loc, name);
  const hsize_t n = values.size();
  Handle space(check(H5Screate_simple(1, &n, nullptr), "create a dataspace"), H5Sclose);
  Handle a(check(H5Acreate2(loc, name.c_str(), H5T_NATIVE_DOUBLE, space, H5P_DEFAULT, H5P_DEFAULT), "create attribute " + name), H5Aclose);
  if (n > 0) check_status(H5Awrite(a, H5T_NATIVE_DOUBLE, values.data()), "write attribute " + name);
}
std::string attr_string(hid_t loc, const std::string& name) {
  Handle a(check(H5Aopen(loc, name.c_str(), H5P_DEFAULT), "open attribute " + name), H5Aclose);
  Handle type(check(H5Aget_type(a), "get an attribute type"), H5Tclose);
  const std::size_t size = H5Tget_size(type);
  std::string out(size, '\0');
  Handle mem(check(H5Tcopy(H5T_C_S1), "copy a type"), H5Tclose);
  H5Tset_size(mem, size);
  H5Tset_cset(mem, H5Tget_cset(type));
  check_status(H5Aread(a, mem, out.data()), "read attribute " + name);
  while (!out.empty() && out.back() == '\0') out.pop_back();
  return out;
}
double attr_double(hid_t loc, const std::string& name) {
  Handle a(check(H5Aopen(loc, name.c_str(), H5P_DEFAULT), "open attribute " + name), H5Aclose);
  double v = 0;
  check_status(H5Aread(a, H5T_NATIVE_DOUBLE, &v), "read attribute " + name);
  return v;
}
std::int64_t attr_int(hid_t loc, const std::string& name) {
  Handle a(check(H5Aopen(loc, name.c_str(), H5P_DEFAULT), "open attribute " + name), H5Aclose);
  std::int64_t v = 0;
  check_status(H5Aread(a, H5T_NATIVE_INT64, &v), "read attribute " + name);
  return v;
}

void replace_atomically(const std::string& tmp_path, const std::string& final_path) {
  const int fd = ::open(tmp_path.c_str(), O_RDONLY);
  if (fd >= 0) {
    ::fsync(fd);
    ::close(fd);
  }
  std::filesystem::rename(tmp_path, final_path);
  const std::string dir = std::filesystem::path(final_path).parent_path().string();
  const int dfd = ::open(dir.empty() ? "." : dir.c_str(), O_RDONLY);
  if (dfd >= 0) {
    ::fsync(dfd);
    ::close(dfd);
  }
}

}  // namespace frazil::h5
