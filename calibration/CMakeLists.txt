# calibration: nonconformity scores, conformal quantiles. Pure arrays; depends on no other
# endocp target.
add_library(endocp_calibration scores.cpp)
target_include_directories(endocp_calibration PUBLIC ${PROJECT_SOURCE_DIR})
