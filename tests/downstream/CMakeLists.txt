# A project outside endocp's tree that uses the installed package, as a user's would:
# find_package(endocp), link endocp::calibration. Configured and built by the test
# Downstream.FindPackageLinksCalibration (tests/downstream/run.cmake) against a
# `cmake --install` of the build into a temporary prefix.
cmake_minimum_required(VERSION 3.18)
project(endocp_downstream LANGUAGES CXX)

find_package(endocp 0.1 REQUIRED COMPONENTS calibration)
add_executable(quantile quantile.cpp)
target_link_libraries(quantile PRIVATE endocp::calibration)
