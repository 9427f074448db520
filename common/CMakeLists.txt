# common: infrastructure every other library may use and that knows nothing of the domain:
# atomic file commits, the random generators, a stopwatch, the HDF5 handle and error-stack
# helpers, the HDF5 file driver of written files, ThreadSanitizer annotations, and the
# Bounds that settings structs validate their fields against. The bottom of the library DAG.
add_library(endocp_common
  atomic_file.cpp
  bounds.cpp
  hdf5_storage_check.cpp
  hdf5_write_driver.cpp
  machine.cpp
)
target_include_directories(endocp_common PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>)
target_link_libraries(endocp_common PRIVATE fmt::fmt hdf5::hdf5)
