// LSTM model files: round trips, groups of a run file, every kind of damage refused with
// a clear message, and the predictor factory sharing one loaded model.
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <limits>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <hdf5.h>

#include "common/atomic_file.h"
#include "predictors/evaluate.h"
#include "predictors/lstm_model.h"
#include "predictors/lstm_predictor.h"
#include "predictors/lstm_sequence_graph.h"
#include "predictors/lstm_trainer.h"
#include "predictors/predictor.h"
#include "predictors/trajectory_source.h"
#include "tests/predictors/lstm_test_data.h"

namespace endocp {
namespace {

using namespace lstm_test;
using ::testing::HasSubstr;

// ---------------------------------------------------------------------------------------
// Model files

std::string TempPath(const std::string& name) {
  return ::testing::TempDir() + "endocp_lstm_" + std::to_string(getpid()) + "_" + name;
}

// Drives both models like the engine over one episode; every prediction must be equal.
void ExpectSamePredictions(const std::shared_ptr<const LstmModel>& model,
                           const std::shared_ptr<const LstmModel>& loaded) {
  LstmPredictor a(model), b(loaded);
  const Trajectory tr = MakeEpisode(3, 25, 2);
  JointState joint(3, 4);
  a.Reset(3, 12);
  b.Reset(3, 12);
  PredictedTrack pa, pb;
  for (int t = 0; t < 25; ++t) {
    for (int i = 0; i < 3; ++i)
      for (int k = 0; k < 4; ++k) joint(i, k) = tr.state[(t * 3 + i) * 4 + k];
    a.Observe(joint);
    b.Observe(joint);
    for (int i = 0; i < 3; ++i) {
      ASSERT_TRUE(a.Predict(i, pa));
      ASSERT_TRUE(b.Predict(i, pb));
      EXPECT_EQ(pa.leftCols(12), pb.leftCols(12));
    }
  }
}

void ExpectBitIdentical(const Eigen::VectorXd& a, const Eigen::VectorXd& b, const char* what) {
  ASSERT_EQ(a.size(), b.size()) << what;
  EXPECT_EQ(0, std::memcmp(a.data(), b.data(), sizeof(double) * a.size())) << what;
}

// Parameters, normalisation, configuration and training text are bit for bit the same.
void ExpectSameModel(const LstmModel& a, const LstmModel& b) {
  ExpectBitIdentical(a.params(), b.params(), "params");
  ExpectBitIdentical(a.normalization.input_mean, b.normalization.input_mean, "input_mean");
  ExpectBitIdentical(a.normalization.input_std, b.normalization.input_std, "input_std");
  ExpectBitIdentical(a.normalization.output_mean, b.normalization.output_mean, "output_mean");
  ExpectBitIdentical(a.normalization.output_std, b.normalization.output_std, "output_std");
  EXPECT_EQ(a.config().num_layers, b.config().num_layers);
  EXPECT_EQ(a.config().hidden, b.config().hidden);
  EXPECT_EQ(a.config().neighbours, b.config().neighbours);
  EXPECT_EQ(0, std::memcmp(&a.config().dt, &b.config().dt, sizeof(double)));
  EXPECT_EQ(a.training_info, b.training_info);
}

TEST(LstmModelFile, RoundTripGivesIdenticalPredictions) {
  auto model = RandomModel(3, 7, 2, 5, 0.4);
  model->training_info = "[train]\nseed = 5\n";
  const std::string path = TempPath("roundtrip.h5");
  SaveLstmModel(*model, path);
  const auto loaded = LoadLstmModel(path);
  EXPECT_EQ(loaded->params(), model->params());
  EXPECT_EQ(loaded->normalization.input_mean, model->normalization.input_mean);
  EXPECT_EQ(loaded->normalization.input_std, model->normalization.input_std);
  EXPECT_EQ(loaded->normalization.output_mean, model->normalization.output_mean);
  EXPECT_EQ(loaded->normalization.output_std, model->normalization.output_std);
  EXPECT_EQ(loaded->config().dt, kDt);
  EXPECT_EQ(loaded->training_info, model->training_info);
  ExpectSamePredictions(model, loaded);
  // Group "/" is the model file itself.
  ExpectSameModel(*model, *LoadLstmModel(path, "/"));
  // No temporary file is left beside the model.
  const std::string temp = path + ".tmp-" + std::to_string(getpid());
  struct stat st {};
  EXPECT_NE(stat(temp.c_str(), &st), 0);
  std::remove(path.c_str());
}

// ---------------------------------------------------------------------------------------
// Models as groups of a larger file (as the run file of `endocp reproduce` holds them)

// Creates `path` with /predictors/a and /predictors/b and no timestamps anywhere, as
// lstm_model.h asks of a caller that wants reproducible bytes.
hid_t CreateRunFile(const std::string& path) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  const hid_t fcpl = H5Pcreate(H5P_FILE_CREATE);
  H5Pset_obj_track_times(fcpl, 0);
  const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
  H5Pset_libver_bounds(fapl, H5F_LIBVER_V18, H5F_LIBVER_LATEST);
  const hid_t file = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, fcpl, fapl);
  H5Pclose(fapl);
  H5Pclose(fcpl);
  EXPECT_GE(file, 0);
  const hid_t gcpl = H5Pcreate(H5P_GROUP_CREATE);
  H5Pset_obj_track_times(gcpl, 0);
  for (const char* g : {"/predictors", "/predictors/a", "/predictors/b"}) {
    const hid_t id = H5Gcreate2(file, g, H5P_DEFAULT, gcpl, H5P_DEFAULT);
    EXPECT_GE(id, 0) << g;
    H5Gclose(id);
  }
  H5Pclose(gcpl);
  return file;
}

void WriteToGroup(const LstmModel& model, hid_t file, const char* group, const std::string& label) {
  const hid_t g = H5Gopen2(file, group, H5P_DEFAULT);
  ASSERT_GE(g, 0) << group;
  WriteLstmModel(model, g, label);
  H5Gclose(g);
}

// Counts the objects below `location` that carry a timestamp.
int TimestampedObjects(hid_t location) {
  int count = 0;
  H5Ovisit2(
      location, H5_INDEX_NAME, H5_ITER_NATIVE,
      [](hid_t, const char*, const H5O_info_t* info, void* data) -> herr_t {
        if (info->ctime != 0 || info->mtime != 0 || info->atime != 0 || info->btime != 0)
          ++*static_cast<int*>(data);
        return 0;
      },
      &count, H5O_INFO_TIME);
  return count;
}

TEST(LstmModelGroup, TwoGroupsOfOneFileReadBackIdentically) {
  auto model = RandomModel(3, 7, 2, 5, 0.4);
  model->training_info = "[train]\nseed = 5\n";
  const std::string path = TempPath("two_groups.h5");
  {
    const hid_t file = CreateRunFile(path);
    WriteToGroup(*model, file, "/predictors/a", path + ":/predictors/a");
    WriteToGroup(*model, file, "/predictors/b", path + ":/predictors/b");
    // The file root holds no model and nothing the writer added has a timestamp.
    EXPECT_LE(H5Aexists(file, "format"), 0);
    EXPECT_EQ(TimestampedObjects(file), 0);
    ASSERT_GE(H5Fclose(file), 0);
  }
  for (const char* group : {"/predictors/a", "/predictors/b"}) {
    SCOPED_TRACE(group);
    const auto loaded = LoadLstmModel(path, group);
    ExpectSameModel(*model, *loaded);
    ExpectSamePredictions(model, loaded);
  }
  // ReadLstmModel on a group the caller opened, and a relative group name.
  {
    const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    ASSERT_GE(file, 0);
    const hid_t g = H5Gopen2(file, "/predictors/b", H5P_DEFAULT);
    ASSERT_GE(g, 0);
    ExpectSameModel(*model, *ReadLstmModel(g, "run.h5:/predictors/b"));
    H5Gclose(g);
    H5Fclose(file);
  }
  ExpectSameModel(*model, *LoadLstmModel(path, "predictors/a"));
  // The group and the model file hold the same model, and a second run file is byte-identical.
  const std::string model_path = TempPath("two_groups_model.h5");
  SaveLstmModel(*model, model_path);
  ExpectSameModel(*LoadLstmModel(model_path), *LoadLstmModel(path, "/predictors/a"));
  const std::string again = TempPath("two_groups_again.h5");
  {
    const hid_t file = CreateRunFile(again);
    WriteToGroup(*model, file, "/predictors/a", again + ":/predictors/a");
    WriteToGroup(*model, file, "/predictors/b", again + ":/predictors/b");
    ASSERT_GE(H5Fclose(file), 0);
  }
  std::ifstream fa(path, std::ios::binary), fb(again, std::ios::binary);
  const std::string bytes_a((std::istreambuf_iterator<char>(fa)), std::istreambuf_iterator<char>());
  const std::string bytes_b((std::istreambuf_iterator<char>(fb)), std::istreambuf_iterator<char>());
  EXPECT_FALSE(bytes_a.empty());
  EXPECT_TRUE(bytes_a == bytes_b);
  std::remove(path.c_str());
  std::remove(model_path.c_str());
  std::remove(again.c_str());
}

class LstmBadModelGroup : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = TempPath(std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) + ".h5");
    file_ = CreateRunFile(path_);
    WriteToGroup(*RandomModel(2, 6, 1, 17, 0.3), file_, "/predictors/a", path_ + ":/predictors/a");
    WriteToGroup(*RandomModel(2, 6, 1, 17, 0.3), file_, "/predictors/b", path_ + ":/predictors/b");
  }
  void TearDown() override {
    if (file_ >= 0) H5Fclose(file_);
    std::remove(path_.c_str());
  }
  // Closes the file after the test's edits; the untouched group /predictors/a still loads.
  void Commit() {
    ASSERT_GE(H5Fclose(file_), 0);
    file_ = -1;
    EXPECT_NO_THROW(LoadLstmModel(path_, "/predictors/a"));
  }
  // Loading `group` must fail with std::runtime_error naming the label and `object`.
  void ExpectLoadError(const std::string& group, const std::string& object, const std::string& reason) {
    const std::string label = path_ + ":" + group;
    try {
      LoadLstmModel(path_, group);
      ADD_FAILURE() << "loading " << group << " succeeded";
    } catch (const std::runtime_error& e) {
      EXPECT_THAT(e.what(), HasSubstr(label + ": "));
      EXPECT_THAT(e.what(), HasSubstr(object));
      EXPECT_THAT(e.what(), HasSubstr(reason));
    }
  }
  std::string path_;
  hid_t file_ = -1;
};

TEST_F(LstmBadModelGroup, MissingGroup) {
  Commit();
  ExpectLoadError("/predictors/nope", "group '/predictors/nope'", "missing");
  ExpectLoadError("/elsewhere/a", "group '/elsewhere/a'", "missing");
  EXPECT_THROW(LoadLstmModel(path_, ""), std::invalid_argument);
}

TEST_F(LstmBadModelGroup, GroupWithoutAModel) {
  Commit();
  ExpectLoadError("/predictors", "attribute 'format'", "not an endocp LSTM model");
  // The file root of a run file is not a model file either.
  try {
    LoadLstmModel(path_, "/");
    ADD_FAILURE() << "loading / succeeded";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr(path_ + ": attribute 'format'"));
  }
}

TEST_F(LstmBadModelGroup, MissingDataset) {
  ASSERT_GE(H5Ldelete(file_, "/predictors/b/lstm/layer_1/w_recurrent", H5P_DEFAULT), 0);
  Commit();
  ExpectLoadError("/predictors/b", "dataset '/lstm/layer_1/w_recurrent'", "missing");
}

TEST_F(LstmBadModelGroup, MissingDatasetGroup) {
  ASSERT_GE(H5Ldelete(file_, "/predictors/b/normalization", H5P_DEFAULT), 0);
  Commit();
  ExpectLoadError("/predictors/b", "dataset '/normalization/input_mean'", "missing");
}

TEST_F(LstmBadModelGroup, MissingAttribute) {
  ASSERT_GE(H5Adelete_by_name(file_, "/predictors/b", "hidden_size", H5P_DEFAULT), 0);
  Commit();
  ExpectLoadError("/predictors/b", "attribute 'hidden_size'", "missing");
}

TEST_F(LstmBadModelGroup, ReadWithACallerLabel) {
  ASSERT_GE(H5Ldelete(file_, "/predictors/b/output/bias", H5P_DEFAULT), 0);
  const hid_t g = H5Gopen2(file_, "/predictors/b", H5P_DEFAULT);
  ASSERT_GE(g, 0);
  try {
    ReadLstmModel(g, "run.h5:/predictors/b");
    ADD_FAILURE() << "reading succeeded";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("run.h5:/predictors/b: dataset '/output/bias': missing"));
  }
  H5Gclose(g);
  // Not a file or group.
  EXPECT_THROW(ReadLstmModel(-1, "run.h5:nothing"), std::runtime_error);
  Commit();
}

TEST_F(LstmBadModelGroup, WritingTwiceIntoOneGroupFails) {
  const hid_t g = H5Gopen2(file_, "/predictors/a", H5P_DEFAULT);
  ASSERT_GE(g, 0);
  try {
    WriteLstmModel(*RandomModel(1, 2, 1, 1), g, "run.h5:/predictors/a");
    ADD_FAILURE() << "writing over a model succeeded";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("run.h5:/predictors/a: attribute 'format'"));
  }
  auto bad = RandomModel(1, 2, 1, 1);
  bad->params()[3] = std::nan("");
  EXPECT_THROW(WriteLstmModel(*bad, g, "run.h5:/predictors/a"), std::invalid_argument);
  H5Gclose(g);
  Commit();
}

// Opens a saved model read-write for the corruption tests.
class ModelFileEditor {
 public:
  explicit ModelFileEditor(const std::string& path) {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    file_ = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    EXPECT_GE(file_, 0);
  }
  ~ModelFileEditor() { H5Fclose(file_); }
  void SetIntAttribute(const char* name, int value) {
    const hid_t a = H5Aopen(file_, name, H5P_DEFAULT);
    ASSERT_GE(a, 0);
    ASSERT_GE(H5Awrite(a, H5T_NATIVE_INT, &value), 0);
    H5Aclose(a);
  }
  void Delete(const char* name) { ASSERT_GE(H5Ldelete(file_, name, H5P_DEFAULT), 0); }
  void Replace(const char* name, std::vector<hsize_t> dims) {
    Delete(name);
    const hid_t space = H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr);
    hsize_t n = 1;
    for (hsize_t d : dims) n *= d;
    std::vector<double> zeros(n, 0.5);
    const hid_t ds = H5Dcreate2(file_, name, H5T_IEEE_F64LE, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    ASSERT_GE(ds, 0);
    H5Dwrite(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, zeros.data());
    H5Dclose(ds);
    H5Sclose(space);
  }
  void PoisonFirst(const char* name) {
    const hid_t ds = H5Dopen2(file_, name, H5P_DEFAULT);
    ASSERT_GE(ds, 0);
    const hid_t space = H5Dget_space(ds);
    const hssize_t n = H5Sget_simple_extent_npoints(space);
    std::vector<double> v(n);
    H5Dread(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
    v[n / 2] = std::nan("");
    H5Dwrite(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
    H5Sclose(space);
    H5Dclose(ds);
  }

 private:
  hid_t file_ = -1;
};

class LstmBadModelFile : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = TempPath(std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()) + ".h5");
    SaveLstmModel(*RandomModel(2, 6, 1, 17, 0.3), path_);
  }
  void TearDown() override { std::remove(path_.c_str()); }
  // Loading must fail with std::runtime_error naming the file and `object`.
  void ExpectLoadError(const std::string& object, const std::string& reason) {
    try {
      LoadLstmModel(path_);
      ADD_FAILURE() << "loading succeeded";
    } catch (const std::runtime_error& e) {
      EXPECT_THAT(e.what(), HasSubstr(path_));
      EXPECT_THAT(e.what(), HasSubstr(object));
      EXPECT_THAT(e.what(), HasSubstr(reason));
    }
    // The predictor factory passes the same error on.
    PredictorSettings s;
    s.kind = PredictorKind::kLstm;
    s.model_path = path_;
    EXPECT_THROW(MakePredictor(s), std::runtime_error);
  }
  std::string path_;
};

TEST_F(LstmBadModelFile, Truncated) {
  struct stat st {};
  ASSERT_EQ(stat(path_.c_str(), &st), 0);
  ASSERT_EQ(truncate(path_.c_str(), st.st_size / 2), 0);
  ExpectLoadError("file", "truncated");
}

TEST_F(LstmBadModelFile, NotHdf5) {
  std::ofstream(path_, std::ios::trunc) << "not a model\n";
  ExpectLoadError("file", "not an HDF5 file");
}

TEST_F(LstmBadModelFile, WrongVersion) {
  ModelFileEditor(path_).SetIntAttribute("format_version", kLstmModelFormatVersion + 1);
  ExpectLoadError("attribute 'format_version'", "found 2");
}

TEST_F(LstmBadModelFile, WrongFeatureCount) {
  ModelFileEditor(path_).SetIntAttribute("num_features", 13);
  ExpectLoadError("attribute 'num_features'", "expected 9");
}

TEST_F(LstmBadModelFile, NeighboursDisagreeWithTheWeights) {
  // Claims 2 neighbours (F = 14, and a matching layout string is absent).
  ModelFileEditor(path_).SetIntAttribute("neighbours", 2);
  ExpectLoadError("attribute 'num_features'", "expected 14");
}

TEST_F(LstmBadModelFile, MissingDataset) {
  ModelFileEditor(path_).Delete("/lstm/layer_1/w_recurrent");
  ExpectLoadError("dataset '/lstm/layer_1/w_recurrent'", "missing");
}

TEST_F(LstmBadModelFile, WrongShape) {
  ModelFileEditor(path_).Replace("/lstm/layer_0/w_input", {24, 10});
  ExpectLoadError("dataset '/lstm/layer_0/w_input'", "expected shape (24, 9), found (24, 10)");
}

TEST_F(LstmBadModelFile, NanWeight) {
  ModelFileEditor(path_).PoisonFirst("/output/weight");
  ExpectLoadError("dataset '/output/weight'", "non-finite");
}

TEST_F(LstmBadModelFile, NonPositiveStd) {
  {
    const hid_t f = H5Fopen(path_.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    const hid_t ds = H5Dopen2(f, "/normalization/output_std", H5P_DEFAULT);
    const double v[2] = {0.0, 1.0};
    ASSERT_GE(H5Dwrite(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v), 0);
    H5Dclose(ds);
    H5Fclose(f);
  }
  ExpectLoadError("dataset '/normalization/output_std'", "not > 0");
}

TEST(LstmModelFile, MissingFileAndMissingPathAreClear) {
  // A missing file is a bad argument, named as every command names it.
  try {
    LoadLstmModel(TempPath("does_not_exist.h5"));
    ADD_FAILURE() << "expected an error";
  } catch (const InputFileError& e) {
    EXPECT_EQ(e.error, ENOENT);
    EXPECT_EQ(std::string(e.what()), "'" + TempPath("does_not_exist.h5") + "' does not exist");
  }
  PredictorSettings s;
  s.kind = PredictorKind::kLstm;
  EXPECT_THROW(MakePredictor(s), std::invalid_argument);  // no model_path
  EXPECT_THROW(SaveLstmModel(*RandomModel(1, 2, 1, 1), "/nonexistent-dir/x.h5"), std::runtime_error);
  auto bad = RandomModel(1, 2, 1, 1);
  bad->params()[3] = std::nan("");
  EXPECT_THROW(SaveLstmModel(*bad, TempPath("nan.h5")), std::invalid_argument);
}

TEST(PredictorFactory, LstmSharesOneLoadedModel) {
  const std::string path = TempPath("shared.h5");
  SaveLstmModel(*RandomModel(1, 4, 1, 2), path);
  PredictorSettings s;
  s.kind = ParsePredictorKind("lstm");
  EXPECT_STREQ(ToString(s.kind), "lstm");
  s.model_path = path;
  LoadPredictorModel(s);
  ASSERT_TRUE(s.lstm_model);
  auto a = MakePredictor(s), b = MakePredictor(s);
  EXPECT_EQ(a->Name(), "lstm");
  EXPECT_EQ(&static_cast<LstmPredictor&>(*a).model(), &static_cast<LstmPredictor&>(*b).model());
  std::remove(path.c_str());
}

}  // namespace
}  // namespace endocp
