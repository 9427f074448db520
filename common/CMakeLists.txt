# common: infrastructure every other library may use and that knows nothing of the domain:
# atomic file commits, the random generators, a stopwatch, the HDF5 handle and error-stack
# helpers, and ThreadSanitizer annotations. The bottom of the library DAG.
add_library(endocp_common
  atomic_file.cpp
)
target_include_directories(endocp_common PUBLIC ${PROJECT_SOURCE_DIR})
