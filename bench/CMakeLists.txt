# One Google Benchmark program per kernel (bench_*.cpp), plus the end-to-end throughput
# tool. Benchmarks are built but never run by ctest.
find_package(benchmark REQUIRED)
file(GLOB bench_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cpp)
foreach(src ${bench_sources})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE endocp_engine benchmark::benchmark benchmark::benchmark_main)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR})
endforeach()

# Peers: the export that bench/peers/torch_lstm.py trains on (docs/performance.md).
add_executable(export_lstm_sequences peers/export_lstm_sequences.cpp)
target_link_libraries(export_lstm_sequences PRIVATE endocp_engine CLI11::CLI11 fmt::fmt)
target_include_directories(export_lstm_sequences PRIVATE ${PROJECT_SOURCE_DIR})
add_test(NAME ExportLstmSequences.MatchesTheEpisodeSet
         COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/peers/test_export.sh $<TARGET_FILE:endocp>
                 $<TARGET_FILE:export_lstm_sequences> ${CMAKE_CURRENT_BINARY_DIR}/test_export)
set_tests_properties(ExportLstmSequences.MatchesTheEpisodeSet PROPERTIES SKIP_RETURN_CODE 77)
