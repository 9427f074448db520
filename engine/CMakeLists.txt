# engine: scenarios, the episode loop, the parallel batch runner and the HDF5 writer.
# Links solvers, predictors and calibration; only tools, tests and bench link it.
# Boost.Math (header-only): the Student-t quantile of the intervals over seeds.
find_package(Boost 1.74 REQUIRED)
add_library(endocp_engine
  episode_record.cpp
  chunk_filters.cpp
  h5_schema.cpp
  episode_set_writer.cpp
  episode_set_reader.cpp
  repeated_sets.cpp
  h5_output.cpp
  scenario.cpp
  fault_injection.cpp
  episode.cpp
  metrics.cpp
  episode_sets.cpp
  batch.cpp
  calibration_reduce.cpp
  training_data.cpp
  journal.cpp
  checkpoint_writer.cpp
  set_run.cpp
  shard_merge.cpp
  file_check.cpp
  protocol.cpp
  protocol_metrics.cpp
  protocol_units.cpp
  run_file.cpp
  seed_study.cpp
)
target_include_directories(endocp_engine PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>)
target_link_libraries(endocp_engine
  PUBLIC endocp_common endocp_solvers endocp_predictors endocp_calibration TBB::tbb Eigen3::Eigen
  PRIVATE hdf5::hdf5 hdf5::hdf5_hl fmt::fmt PkgConfig::LIBDEFLATE Boost::headers)
