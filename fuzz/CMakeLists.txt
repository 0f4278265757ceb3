# Fuzz harnesses: fuzz/fuzz_<name>.cpp feeds one reader of outside bytes (docs/reliability.md: bad
# input is an lde::Error, never a crash). Two builds of the same sources:
#   - LDE_BUILD_FUZZ=ON (clang, scripts/fuzz.sh): libFuzzer binaries fuzz_<name> with ASan+UBSan;
#   - the tests (any compiler): fuzz_regress_<name>, the harness behind standalone_main.cpp, run in
#     CTest over the committed corpus (corpus/<name>) and every crash input found (crashes/<name>).
set(LDE_FUZZ_HARNESSES pcd packet detections profile native opv2v dair v2xsim checkpoint)
set(LDE_FUZZ_DEPS_pcd lde_io)
set(LDE_FUZZ_DEPS_packet lde_comm ZLIB::ZLIB)
set(LDE_FUZZ_DEPS_detections lde_io)
set(LDE_FUZZ_DEPS_profile lde_core_module yaml-cpp)
set(LDE_FUZZ_DEPS_native lde_io)
set(LDE_FUZZ_DEPS_opv2v lde_io)
set(LDE_FUZZ_DEPS_dair lde_io)
set(LDE_FUZZ_DEPS_v2xsim lde_io)
set(LDE_FUZZ_DEPS_checkpoint lde_io)
# The profile loader lives in lde_nn but is torch-free: compile it into its harness directly.
set(LDE_FUZZ_SOURCES_profile ${CMAKE_SOURCE_DIR}/src/nn/config.cpp)

add_library(lde_fuzz_util STATIC fuzz_util.cpp)
target_include_directories(lde_fuzz_util PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_definitions(lde_fuzz_util PUBLIC LDE_TEST_DATA_DIR="${CMAKE_SOURCE_DIR}/tests/fixtures")
target_compile_options(lde_fuzz_util PRIVATE ${LDE_WARNINGS} ${LDE_SANITIZE_FLAGS})
target_link_libraries(lde_fuzz_util PUBLIC lde_core_module)

function(lde_fuzz_executable target name)
  add_executable(${target} ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_${name}.cpp ${LDE_FUZZ_SOURCES_${name}} ${ARGN})
  target_compile_options(${target} PRIVATE ${LDE_WARNINGS} ${LDE_SANITIZE_FLAGS})
  target_link_libraries(${target} PRIVATE lde_fuzz_util ${LDE_FUZZ_DEPS_${name}})
endfunction()

foreach(name IN LISTS LDE_FUZZ_HARNESSES)
  if(LDE_BUILD_FUZZ)
    lde_fuzz_executable(fuzz_${name} ${name})
    target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  endif()
  if(LDE_BUILD_TESTS)
    lde_fuzz_executable(fuzz_regress_${name} ${name} ${CMAKE_CURRENT_SOURCE_DIR}/standalone_main.cpp)
    set(_inputs ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/crashes/${name})
      list(APPEND _inputs ${CMAKE_CURRENT_SOURCE_DIR}/crashes/${name})
    endif()
    add_test(NAME fuzz.regress.${name} COMMAND fuzz_regress_${name} ${_inputs})
    set_tests_properties(fuzz.regress.${name} PROPERTIES LABELS fuzz)
  endif()
endforeach()

if(LDE_BUILD_FUZZ)
  # Generated seeds (binary PCDs, packets): scripts/fuzz.sh --seeds.
  add_executable(fuzz_make_seeds make_seeds.cpp)
  target_compile_options(fuzz_make_seeds PRIVATE ${LDE_SANITIZE_FLAGS})
  target_link_options(fuzz_make_seeds PRIVATE -fsanitize=address,undefined)
  target_link_libraries(fuzz_make_seeds PRIVATE lde_fuzz_util lde_io lde_comm)
endif()
