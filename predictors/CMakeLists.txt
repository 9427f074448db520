# predictors: trajectory predictors (TrajPred). Depends on no other endocp target.
add_library(endocp_predictors predictor.cpp)
target_include_directories(endocp_predictors PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(endocp_predictors PUBLIC Eigen3::Eigen)
