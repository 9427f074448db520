#include "predictors/lstm_model.h"

#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include <fmt/format.h>
#include <hdf5.h>

#include "common/atomic_file.h"
#include "common/hdf5_handle.h"
#include "common/hdf5_storage_check.h"
#include "common/hdf5_write_driver.h"

namespace endocp {

// ---------------------------------------------------------------------------------------
// Model

void LstmConfig::ValidateArchitecture() const {
  RequireIn(num_layers, kNumLayersBounds, "LstmConfig.num_layers");
  RequireIn(hidden, kHiddenBounds, "LstmConfig.hidden");
  RequireIn(neighbours, kNeighboursBounds, "LstmConfig.neighbours");
}

void LstmConfig::Validate() const {
  ValidateArchitecture();
  RequireIn(dt, Bounds::Above(0), "LstmConfig.dt");
}

LstmModel::LstmModel(const LstmConfig& config) : config_(config) {
  config_.Validate();
  int64_t offset = 0;
  for (int l = 0; l < num_layers(); ++l) {
    layer_offset_[l] = offset;
    offset += 4LL * hidden() * (layer_input(l) + hidden() + 1);
  }
  layer_offset_[num_layers()] = offset;
  offset += kLstmOutputs * (hidden() + 1);
  params_ = Eigen::VectorXd::Zero(offset);
  const int f = num_features();
  normalization.input_mean = Eigen::VectorXd::Zero(f);
  normalization.input_std = Eigen::VectorXd::Ones(f);
  normalization.output_mean = Eigen::VectorXd::Zero(kLstmOutputs);
  normalization.output_std = Eigen::VectorXd::Ones(kLstmOutputs);
}

void LstmModel::Validate(const std::string& what) const {
  auto check = [&](const Eigen::VectorXd& v, Eigen::Index n, const char* name, bool positive) {
    if (v.size() != n)
      throw std::invalid_argument(
          fmt::format("{}: {} has {} values, expected {}", what, name, v.size(), n));
    for (Eigen::Index i = 0; i < n; ++i) {
      if (!std::isfinite(v[i]) || (positive && !(v[i] > 0)))
        throw std::invalid_argument(fmt::format("{}: {}[{}] = {} is not {}", what, name, i,
                                                v[i], positive ? "finite and > 0" : "finite"));
    }
  };
  check(normalization.input_mean, num_features(), "input_mean", false);
  check(normalization.input_std, num_features(), "input_std", true);
  check(normalization.output_mean, kLstmOutputs, "output_mean", false);
  check(normalization.output_std, kLstmOutputs, "output_std", true);
  check(params_, params_.size(), "params", false);
}

// ---------------------------------------------------------------------------------------
// HDF5 helpers

namespace {

using h5::Handle;
using h5::QuietHdf5;
using h5::TakeHdf5Error;

[[noreturn]] void Fail(const std::string& file, const std::string& what, const std::string& why) {
  throw std::runtime_error(fmt::format("{}: {}: {}", file, what, why));
}

// A refused write (disk full, file-size limit) is a WriteFailure, like the engine's files;
// a chunk that fails its checksum is h5::DamagedData "<file>: <what>: checksum mismatch ...".
hid_t CheckId(hid_t id, const std::string& file, const std::string& what, const char* op) {
  if (id < 0) h5::ThrowHdf5(file, what, op);
  return id;
}

void CheckOk(herr_t rc, const std::string& file, const std::string& what, const char* op) {
  if (rc < 0) h5::ThrowHdf5(file, what, op);
}

static_assert(std::is_same_v<hid_t, int64_t>, "the header passes HDF5 locations as int64_t");

// Object names are written and reported as absolute paths within the model ("/lstm/..."),
// but addressed relative to the model's location, which may be a group of a larger file.
std::string LayerGroup(int l) { return fmt::format("/lstm/layer_{}", l); }
const char* Relative(const std::string& name) {
  return name.size() > 1 && name[0] == '/' ? name.c_str() + 1 : name.c_str();
}

// True if every component of `name` (absolute within the model, or relative) exists below
// `location`.
bool LinkExists(hid_t location, const std::string& name) {
  const std::string rel = Relative(name);
  size_t pos = 0;
  while (true) {
    const size_t next = rel.find('/', pos);
    const std::string prefix = rel.substr(0, next);
    const htri_t e = H5Lexists(location, prefix.c_str(), H5P_DEFAULT);
    if (e <= 0) {
      H5Eclear2(H5E_DEFAULT);
      return false;
    }
    if (next == std::string::npos) return true;
    pos = next + 1;
  }
}

// The model's location must be an open file or group.
void CheckLocation(hid_t location, const std::string& label) {
  const H5I_type_t type = H5Iget_type(location);
  if (type != H5I_FILE && type != H5I_GROUP) {
    H5Eclear2(H5E_DEFAULT);
    Fail(label, "location", fmt::format("id {} is not an open HDF5 file or group", location));
  }
}

// --- writing

class Writer {
 public:
  Writer(hid_t location, std::string label, bool checksum)
      : loc_(location), label_(std::move(label)), checksum_(checksum) {}

  void Group(const std::string& name) {
    Handle gcpl(CheckId(H5Pcreate(H5P_GROUP_CREATE), label_, name, "H5Pcreate"), H5Pclose);
    CheckOk(H5Pset_obj_track_times(gcpl.get(), 0), label_, name, "H5Pset_obj_track_times");
    CheckOk(h5::SetCompactMetadata(gcpl.get(), true) ? 0 : -1, label_, name, "H5Pset_*_phase_change");
    Handle g(CheckId(H5Gcreate2(loc_, Relative(name), H5P_DEFAULT, gcpl.get(), H5P_DEFAULT), label_,
                     "group '" + name + "'", "H5Gcreate2"),
             H5Gclose);
  }

  // A column-major (rows, cols) block stored as a C-order (rows, cols) dataset; cols = 0
  // writes a 1-D dataset of `rows` values.
  void Matrix(const std::string& name, const double* data, int rows, int cols) {
    const std::string what = "dataset '" + name + "'";
    std::vector<double> c_order(static_cast<size_t>(rows) * std::max(cols, 1));
    if (cols == 0) {
      std::copy(data, data + rows, c_order.begin());
    } else {
      for (int r = 0; r < rows; ++r)
        for (int c = 0; c < cols; ++c) c_order[static_cast<size_t>(r) * cols + c] = data[c * rows + r];
    }
    const hsize_t dims[2] = {static_cast<hsize_t>(rows), static_cast<hsize_t>(cols)};
    Handle space(CheckId(H5Screate_simple(cols == 0 ? 1 : 2, dims, nullptr), label_, what,
                         "H5Screate_simple"),
                 H5Sclose);
    Handle dcpl(CheckId(H5Pcreate(H5P_DATASET_CREATE), label_, what, "H5Pcreate"), H5Pclose);
    CheckOk(H5Pset_obj_track_times(dcpl.get(), 0), label_, what, "H5Pset_obj_track_times");
    CheckOk(h5::SetCompactMetadata(dcpl.get(), false) ? 0 : -1, label_, what, "H5Pset_attr_phase_change");
    if (!h5::SetWrittenOnceLayout(dcpl.get(), dims, cols == 0 ? 1 : 2, sizeof(double), checksum_))
      h5::ThrowHdf5(label_, what, "H5Pset_layout/H5Pset_chunk");
    Handle ds(CheckId(H5Dcreate2(loc_, Relative(name), H5T_IEEE_F64LE, space.get(), H5P_DEFAULT,
                                 dcpl.get(), H5P_DEFAULT),
                      label_, what, "H5Dcreate2"),
              H5Dclose);
    CheckOk(H5Dwrite(ds.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, c_order.data()),
            label_, what, "H5Dwrite");
  }

  void IntAttr(const char* name, int value) {
    Attr(name, H5T_STD_I32LE, H5T_NATIVE_INT, &value);
  }
  void DoubleAttr(const char* name, double value) {
    Attr(name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &value);
  }
  void StringAttr(const char* name, const std::string& value) {
    const std::string what = fmt::format("attribute '{}'", name);
    Handle type(CheckId(H5Tcopy(H5T_C_S1), label_, what, "H5Tcopy"), H5Tclose);
    CheckOk(H5Tset_size(type.get(), std::max<size_t>(value.size(), 1)), label_, what, "H5Tset_size");
    CheckOk(H5Tset_strpad(type.get(), H5T_STR_NULLPAD), label_, what, "H5Tset_strpad");
    CheckOk(H5Tset_cset(type.get(), H5T_CSET_UTF8), label_, what, "H5Tset_cset");
    std::string buf = value.empty() ? std::string(1, '\0') : value;
    Handle space(CheckId(H5Screate(H5S_SCALAR), label_, what, "H5Screate"), H5Sclose);
    Handle a(CheckId(H5Acreate2(loc_, name, type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT),
                     label_, what, "H5Acreate2"),
             H5Aclose);
    CheckOk(H5Awrite(a.get(), type.get(), buf.data()), label_, what, "H5Awrite");
  }

 private:
  void Attr(const char* name, hid_t file_type, hid_t mem_type, const void* value) {
    const std::string what = fmt::format("attribute '{}'", name);
    Handle space(CheckId(H5Screate(H5S_SCALAR), label_, what, "H5Screate"), H5Sclose);
    Handle a(CheckId(H5Acreate2(loc_, name, file_type, space.get(), H5P_DEFAULT, H5P_DEFAULT),
                     label_, what, "H5Acreate2"),
             H5Aclose);
    CheckOk(H5Awrite(a.get(), mem_type, value), label_, what, "H5Awrite");
  }

  hid_t loc_;
  std::string label_;
  bool checksum_;
};

// --- reading

class Reader {
 public:
  Reader(hid_t location, std::string label) : loc_(location), label_(std::move(label)) {}

  int IntAttr(const char* name) {
    Handle a = OpenAttr(name);
    const std::string what = fmt::format("attribute '{}'", name);
    Handle type(CheckId(H5Aget_type(a.get()), label_, what, "H5Aget_type"), H5Tclose);
    if (H5Tget_class(type.get()) != H5T_INTEGER) Fail(label_, what, "expected an integer");
    RequireScalar(a.get(), what);
    long long v = 0;
    CheckOk(H5Aread(a.get(), H5T_NATIVE_LLONG, &v), label_, what, "H5Aread");
    if (v < -(1LL << 31) || v > (1LL << 31) - 1) Fail(label_, what, fmt::format("value {} out of range", v));
    return static_cast<int>(v);
  }

  double DoubleAttr(const char* name) {
    Handle a = OpenAttr(name);
    const std::string what = fmt::format("attribute '{}'", name);
    Handle type(CheckId(H5Aget_type(a.get()), label_, what, "H5Aget_type"), H5Tclose);
    if (H5Tget_class(type.get()) != H5T_FLOAT) Fail(label_, what, "expected a floating-point value");
    RequireScalar(a.get(), what);
    double v = 0;
    CheckOk(H5Aread(a.get(), H5T_NATIVE_DOUBLE, &v), label_, what, "H5Aread");
    return v;
  }

  std::string StringAttr(const char* name) {
    Handle a = OpenAttr(name);
    std::string value;
    const std::string problem = h5::ReadStringAttribute(a.get(), &value);
    if (!problem.empty()) {
      Fail(label_, fmt::format("attribute '{}'", name), "expected a string, found " + problem);
    }
    return value;
  }

  bool HasAttr(const char* name) { return H5Aexists(loc_, name) > 0; }

  // Reads a float dataset of shape (rows, cols) (cols = 0: 1-D of rows) into column-major
  // `out`, checking presence, class, shape and finiteness.
  void Matrix(const std::string& name, int rows, int cols, double* out) {
    const std::string what = "dataset '" + name + "'";
    if (!LinkExists(loc_, name)) Fail(label_, what, "missing");
    Handle ds(CheckId(H5Dopen2(loc_, Relative(name), H5P_DEFAULT), label_, what, "H5Dopen2"), H5Dclose);
    Handle type(CheckId(H5Dget_type(ds.get()), label_, what, "H5Dget_type"), H5Tclose);
    if (H5Tget_class(type.get()) != H5T_FLOAT)
      Fail(label_, what, "expected a floating-point dataset");
    Handle space(CheckId(H5Dget_space(ds.get()), label_, what, "H5Dget_space"), H5Sclose);
    const int rank = H5Sget_simple_extent_ndims(space.get());
    hsize_t dims[8] = {};
    if (rank < 0 || rank > 8 || H5Sget_simple_extent_dims(space.get(), dims, nullptr) < 0)
      Fail(label_, what, "cannot read the dataspace: " + TakeHdf5Error());
    const int want_rank = cols == 0 ? 1 : 2;
    const std::string want = cols == 0 ? fmt::format("({})", rows) : fmt::format("({}, {})", rows, cols);
    std::string found = "(";
    for (int i = 0; i < rank; ++i) found += (i ? ", " : "") + std::to_string(dims[i]);
    found += ")";
    if (rank != want_rank || dims[0] != static_cast<hsize_t>(rows) ||
        (cols != 0 && dims[1] != static_cast<hsize_t>(cols)))
      Fail(label_, what, fmt::format("expected shape {}, found {}", want, found));
    const std::string storage = h5::StorageProblem(ds.get());
    if (!storage.empty()) throw DamagedData(label_ + ": " + what + ": " + storage);
    std::vector<double> c_order(static_cast<size_t>(rows) * std::max(cols, 1));
    CheckOk(H5Dread(ds.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, c_order.data()),
            label_, what, "H5Dread");
    for (size_t i = 0; i < c_order.size(); ++i) {
      if (!std::isfinite(c_order[i])) {
        const std::string at = cols == 0 ? fmt::format("[{}]", i)
                                         : fmt::format("[{}, {}]", i / cols, i % cols);
        Fail(label_, what, fmt::format("non-finite value {} at {}", c_order[i], at));
      }
    }
    if (cols == 0) {
      std::copy(c_order.begin(), c_order.end(), out);
    } else {
      for (int r = 0; r < rows; ++r)
        for (int c = 0; c < cols; ++c) out[c * rows + r] = c_order[static_cast<size_t>(r) * cols + c];
    }
  }

 private:
  Handle OpenAttr(const char* name) {
    const std::string what = fmt::format("attribute '{}'", name);
    const htri_t exists = H5Aexists(loc_, name);
    if (exists < 0) Fail(label_, what, "H5Aexists failed: " + TakeHdf5Error());
    if (exists == 0) Fail(label_, what, "missing");
    return Handle(CheckId(H5Aopen(loc_, name, H5P_DEFAULT), label_, what, "H5Aopen"), H5Aclose);
  }

  void RequireScalar(hid_t attr, const std::string& what) {
    Handle space(CheckId(H5Aget_space(attr), label_, what, "H5Aget_space"), H5Sclose);
    if (H5Sget_simple_extent_npoints(space.get()) != 1) Fail(label_, what, "expected a single value");
  }

  hid_t loc_;
  std::string label_;
};

}  // namespace

// ---------------------------------------------------------------------------------------
// Write / read at a location, save / load a file

void WriteLstmModel(const LstmModel& model, int64_t location, const std::string& label,
                    bool checksum) {
  model.Validate("WriteLstmModel");
  QuietHdf5();
  CheckLocation(location, label);
  Writer w(location, label, checksum);
  const LstmConfig& c = model.config();
  w.StringAttr("format", kLstmModelFormat);
  w.IntAttr("format_version", kLstmModelFormatVersion);
  w.IntAttr("num_layers", c.num_layers);
  w.IntAttr("hidden_size", c.hidden);
  w.IntAttr("neighbours", c.neighbours);
  w.IntAttr("num_features", c.num_features());
  w.IntAttr("feature_layout_version", kLstmFeatureLayoutVersion);
  w.StringAttr("feature_layout", LstmFeatureLayout(c.neighbours));
  w.StringAttr("gate_order", "i,f,g,o");
  w.DoubleAttr("dt", c.dt);
  w.StringAttr("training", model.training_info);

  const int f = c.num_features(), h = c.hidden;
  const LstmNormalization& n = model.normalization;
  w.Group("/normalization");
  w.Matrix("/normalization/input_mean", n.input_mean.data(), f, 0);
  w.Matrix("/normalization/input_std", n.input_std.data(), f, 0);
  w.Matrix("/normalization/output_mean", n.output_mean.data(), kLstmOutputs, 0);
  w.Matrix("/normalization/output_std", n.output_std.data(), kLstmOutputs, 0);
  w.Group("/lstm");
  for (int l = 0; l < c.num_layers; ++l) {
    const std::string g = LayerGroup(l);
    w.Group(g);
    w.Matrix(g + "/w_input", model.w(l), 4 * h, model.layer_input(l));
    w.Matrix(g + "/w_recurrent", model.u(l), 4 * h, h);
    w.Matrix(g + "/bias", model.b(l), 4 * h, 0);
  }
  w.Group("/output");
  w.Matrix("/output/weight", model.out_w(), kLstmOutputs, h);
  w.Matrix("/output/bias", model.out_b(), kLstmOutputs, 0);
}

void SaveLstmModel(const LstmModel& model, const std::string& path, bool checksum) {
  model.Validate("SaveLstmModel");
  QuietHdf5();
  const std::string target = OutputTargetProblem(path);
  if (!target.empty()) Fail(path, "output", target);
  const std::string temp = TemporaryPathFor(path);
  bool created = false, committed = false;
  struct Cleanup {  // removes only the temporary this call created
    const std::string& temp;
    const bool& created;
    const bool& committed;
    ~Cleanup() {
      if (created && !committed) std::remove(temp.c_str());
    }
  } cleanup{temp, created, committed};

  {
    const std::string what = "file";
    Handle fcpl(CheckId(H5Pcreate(H5P_FILE_CREATE), path, what, "H5Pcreate"), H5Pclose);
    CheckOk(H5Pset_obj_track_times(fcpl.get(), 0), path, what, "H5Pset_obj_track_times");
    CheckOk(h5::SetCompactMetadata(fcpl.get(), true) ? 0 : -1, path, what, "H5Pset_*_phase_change");
    Handle fapl(CheckId(H5Pcreate(H5P_FILE_ACCESS), path, what, "H5Pcreate"), H5Pclose);
    CheckOk(H5Pset_libver_bounds(fapl.get(), H5F_LIBVER_V18, H5F_LIBVER_LATEST), path, what,
            "H5Pset_libver_bounds");
    CheckOk(h5::SetWriterAccess(fapl.get()), path, what, "H5Pset_fclose_degree/H5Pset_driver");
    // Exclusive: nothing planted under the fresh name is followed or truncated.
    const hid_t fid = H5Fcreate(temp.c_str(), H5F_ACC_EXCL, fcpl.get(), fapl.get());
    if (fid < 0)
      Fail(path, "cannot create '" + temp + "'", TakeHdf5Error() + " (does the directory exist?)");
    created = true;
    Handle file(fid, H5Fclose);
    WriteLstmModel(model, file.get(), path, checksum);
    CheckOk(H5Fflush(file.get(), H5F_SCOPE_GLOBAL), path, "file '" + temp + "'", "H5Fflush");
    CheckOk(file.Close(), path, "file '" + temp + "'", "H5Fclose");
    h5::ThrowIfWriteRefused(temp, path, "file '" + temp + "'", "H5Fclose");
  }
  const std::string failure = CommitAtomically(temp, path, &committed);
  if (!failure.empty()) Fail(path, "commit", failure);
}

std::shared_ptr<const LstmModel> ReadLstmModel(int64_t location, const std::string& label) {
  QuietHdf5();
  CheckLocation(location, label);
  Reader r(location, label);

  if (!r.HasAttr("format"))
    Fail(label, "attribute 'format'",
         fmt::format("missing: not an endocp LSTM model (expected format '{}')", kLstmModelFormat));
  const std::string format = r.StringAttr("format");
  if (format != kLstmModelFormat)
    Fail(label, "attribute 'format'", fmt::format("expected '{}', found '{}' (not an LSTM model)",
                                                  kLstmModelFormat, format));
  const int version = r.IntAttr("format_version");
  if (version != kLstmModelFormatVersion)
    Fail(label, "attribute 'format_version'",
         fmt::format("this build reads version {}, found {}", kLstmModelFormatVersion, version));
  LstmConfig c;
  c.num_layers = r.IntAttr("num_layers");
  c.hidden = r.IntAttr("hidden_size");
  c.neighbours = r.IntAttr("neighbours");
  c.dt = r.DoubleAttr("dt");
  try {
    c.Validate();
  } catch (const std::invalid_argument& e) {
    Fail(label, "attributes", e.what());
  }
  const int layout_version = r.IntAttr("feature_layout_version");
  if (layout_version != kLstmFeatureLayoutVersion)
    Fail(label, "attribute 'feature_layout_version'",
         fmt::format("this build computes layout {}, found {}", kLstmFeatureLayoutVersion,
                     layout_version));
  const int num_features = r.IntAttr("num_features");
  if (num_features != c.num_features())
    Fail(label, "attribute 'num_features'",
         fmt::format("expected {} features for {} neighbours (4 + 5 K), found {}", c.num_features(),
                     c.neighbours, num_features));
  const std::string layout = r.StringAttr("feature_layout");
  if (layout != LstmFeatureLayout(c.neighbours))
    Fail(label, "attribute 'feature_layout'",
         fmt::format("expected '{}', found '{}'", LstmFeatureLayout(c.neighbours), layout));
  const std::string gates = r.StringAttr("gate_order");
  if (gates != "i,f,g,o")
    Fail(label, "attribute 'gate_order'", fmt::format("expected 'i,f,g,o', found '{}'", gates));

  auto model = std::make_shared<LstmModel>(c);
  if (r.HasAttr("training")) model->training_info = r.StringAttr("training");
  const int f = c.num_features(), h = c.hidden;
  LstmNormalization& n = model->normalization;
  r.Matrix("/normalization/input_mean", f, 0, n.input_mean.data());
  r.Matrix("/normalization/input_std", f, 0, n.input_std.data());
  r.Matrix("/normalization/output_mean", kLstmOutputs, 0, n.output_mean.data());
  r.Matrix("/normalization/output_std", kLstmOutputs, 0, n.output_std.data());
  double* p = model->params().data();
  for (int l = 0; l < c.num_layers; ++l) {
    const std::string g = LayerGroup(l);
    r.Matrix(g + "/w_input", 4 * h, model->layer_input(l), p + model->w_offset(l));
    r.Matrix(g + "/w_recurrent", 4 * h, h, p + model->u_offset(l));
    r.Matrix(g + "/bias", 4 * h, 0, p + model->b_offset(l));
  }
  r.Matrix("/output/weight", kLstmOutputs, h, p + model->out_w_offset());
  r.Matrix("/output/bias", kLstmOutputs, 0, p + model->out_b_offset());
  for (int i = 0; i < f; ++i) {
    if (!(n.input_std[i] > 0))
      Fail(label, "dataset '/normalization/input_std'", fmt::format("value {} at [{}] is not > 0", n.input_std[i], i));
  }
  for (int i = 0; i < kLstmOutputs; ++i) {
    if (!(n.output_std[i] > 0))
      Fail(label, "dataset '/normalization/output_std'", fmt::format("value {} at [{}] is not > 0", n.output_std[i], i));
  }
  // An extra layer group means the file was written for another configuration.
  const std::string extra = LayerGroup(c.num_layers);
  if (LinkExists(location, extra))
    Fail(label, "group '" + extra + "'", fmt::format("present, but num_layers = {}", c.num_layers));
  H5Eclear2(H5E_DEFAULT);
  return model;
}

namespace {

// Checks that `path` is a readable HDF5 file and opens it read-only.
Handle OpenModelFile(const std::string& path) {
  QuietHdf5();
  if (path.empty()) throw std::invalid_argument("LSTM model path is empty");
  RequireInputFile(path);
  const htri_t is_hdf5 = H5Fis_hdf5(path.c_str());
  if (is_hdf5 <= 0) {
    H5Eclear2(H5E_DEFAULT);
    Fail(path, "file", "not an HDF5 file");
  }
  const hid_t fid = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (fid < 0) Fail(path, "file", "cannot open (truncated or corrupt?): " + TakeHdf5Error());
  return Handle(fid, H5Fclose);
}

}  // namespace

std::shared_ptr<const LstmModel> LoadLstmModel(const std::string& path) {
  Handle file = OpenModelFile(path);
  return ReadLstmModel(file.get(), path);
}

std::shared_ptr<const LstmModel> LoadLstmModel(const std::string& path, const std::string& group) {
  if (group.empty()) throw std::invalid_argument("LSTM model group is empty (use \"/\" for the file root)");
  if (group == "/") return LoadLstmModel(path);
  Handle file = OpenModelFile(path);
  const std::string label = path + ":" + group;
  const std::string what = "group '" + group + "'";
  if (!LinkExists(file.get(), group)) Fail(label, what, "missing");
  Handle g(CheckId(H5Gopen2(file.get(), group.c_str(), H5P_DEFAULT), label, what,
                   "H5Gopen2 (is it a group?)"),
           H5Gclose);
  return ReadLstmModel(g.get(), label);
}

}  // namespace endocp
