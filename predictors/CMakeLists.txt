# predictors: trajectory predictors (TrajPred): constant velocity and the LSTM (inference,
# HDF5 model files, training), and their offline ADE/FDE evaluation. Depends only on
# endocp_common.
add_library(endocp_predictors
  predictor.cpp
  trajectory_source.cpp
  evaluate.cpp
  lstm_model.cpp
  lstm_kernels.cpp
  lstm_predictor.cpp
  lstm_sequence_graph.cpp
  lstm_trainer.cpp
)
target_include_directories(endocp_predictors PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>)
# HDF5 is public so tests can build malformed model files with the raw C API.
target_link_libraries(endocp_predictors
  PUBLIC endocp_common Eigen3::Eigen hdf5::hdf5
  PRIVATE TBB::tbb fmt::fmt)
