# calibration: nonconformity scores, conformal quantiles with the dataset-conditional Beta
# adjustment, and the smoothing filter. Pure arrays; depends only on endocp_common.
# Boost.Math (header-only, libboost-math-dev) provides the Beta quantile.
find_package(Boost 1.74 REQUIRED)
add_library(endocp_calibration scores.cpp conformal.cpp wasserstein.cpp adaptive_conformal.cpp)
target_include_directories(endocp_calibration PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>)
target_link_libraries(endocp_calibration PUBLIC endocp_common PRIVATE Boost::headers)
