cmake_minimum_required(VERSION 3.25)
project(lde VERSION 0.1.0 LANGUAGES CXX)

# ---------------------------------------------------------------------------------------------
# Options
option(LDE_BUILD_TESTS "Build the GoogleTest suites" ON)
option(LDE_BUILD_BENCH "Build the Google Benchmark micro-benchmarks" OFF)
option(LDE_SANITIZE "ASan + UBSan for the torch-free code (disables the torch targets)" OFF)
option(LDE_WITH_TORCH "Build lde_nn and the torch commands (LibTorch)" ON)
option(LDE_BUILD_FUZZ "libFuzzer harnesses in fuzz/ (clang; torch-free; see scripts/fuzz.sh)" OFF)

if(LDE_SANITIZE)
  set(LDE_WITH_TORCH OFF)
  message(STATUS "LDE_SANITIZE=ON: building only the torch-free code, with ASan + UBSan")
endif()
if(LDE_BUILD_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "LDE_BUILD_FUZZ=ON needs clang (scripts/fuzz.sh uses clang++-14)")
  endif()
  set(LDE_WITH_TORCH OFF)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

# ccache, made to accept precompiled headers (ccache 4.7 takes its settings from the environment).
find_program(LDE_CCACHE ccache)
if(LDE_CCACHE)
  set(_lde_launcher ${CMAKE_COMMAND} -E env
      CCACHE_SLOPPINESS=pch_defines,time_macros,include_file_mtime,include_file_ctime
      # Paths below the source tree hash as relative, so a fresh clone elsewhere (CI) hits the cache.
      CCACHE_BASEDIR=${CMAKE_SOURCE_DIR}
      ${LDE_CCACHE})
  set(CMAKE_CXX_COMPILER_LAUNCHER ${_lde_launcher})
  message(STATUS "Using ccache: ${LDE_CCACHE}")
endif()

# ---------------------------------------------------------------------------------------------
# Dependencies (Debian packages, see scripts/setup.sh)
find_package(Threads REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(fmt REQUIRED)
find_package(spdlog REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(ZLIB REQUIRED)
find_package(CLI11 REQUIRED)
find_package(embree 3 REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(CAIRO REQUIRED IMPORTED_TARGET cairo)
find_library(LZF_LIBRARY lzf REQUIRED)
find_path(LZF_INCLUDE_DIR lzf.h PATH_SUFFIXES liblzf REQUIRED)

set(LDE_WARNINGS -Wall -Wextra -Wpedantic -Wno-sign-compare)
# GCC 12 warns about every member a C++20 designated initializer leaves at its in-class default
# ({.target_labels = true}: the point of designating them); the modules that use them say so.
set(LDE_DESIGNATED_INIT -Wno-missing-field-initializers)

set(LDE_SANITIZE_FLAGS)
if(LDE_SANITIZE)
  set(LDE_SANITIZE_FLAGS -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
endif()
if(LDE_BUILD_FUZZ)
  # Coverage instrumentation for libFuzzer in every library; the harnesses add -fsanitize=fuzzer.
  set(LDE_SANITIZE_FLAGS -fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer
      -fno-sanitize-recover=undefined)
endif()

# ---------------------------------------------------------------------------------------------
# lde_core: every torch-free module. Each module is its own static library lde_<module> (sources
# collected per folder, so adding a file needs no edit here) with the dependencies of docs/architecture.md;
# a module's tests link only that module, so a module builds and tests without the others.
# lde_core links them all.
set(LDE_CORE_MODULES core io sim comm labels eval viz data pipeline)
set(LDE_NN_MODULES nn adapt experiment)

set(LDE_DEPS_core Eigen3::Eigen fmt::fmt spdlog::spdlog Threads::Threads)
set(LDE_DEPS_io lde_core_module yaml-cpp nlohmann_json::nlohmann_json ${LZF_LIBRARY})
set(LDE_DEPS_sim lde_core_module embree)
set(LDE_DEPS_comm lde_core_module ZLIB::ZLIB)  # zlib: CRC-32 of the feature packets
set(LDE_DEPS_labels lde_core_module)
set(LDE_DEPS_eval lde_core_module)
set(LDE_DEPS_viz lde_core_module PkgConfig::CAIRO)
set(LDE_DEPS_data lde_io lde_sim lde_labels lde_eval)
set(LDE_DEPS_pipeline lde_io)  # the experiment runner's torch-free engine: store, plan, executors

add_library(lde_core INTERFACE)
add_library(lde::core ALIAS lde_core)
foreach(m IN LISTS LDE_CORE_MODULES)
  file(GLOB _s CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/${m}/*.cpp)
  if(NOT _s)
    continue()
  endif()
  set(_target lde_${m})
  if(m STREQUAL "core")
    set(_target lde_core_module)  # the `core` module; `lde_core` is the whole torch-free library
  endif()
  add_library(${_target} STATIC ${_s})
  target_include_directories(${_target} PUBLIC ${CMAKE_SOURCE_DIR}/include)
  target_include_directories(${_target} PRIVATE ${LZF_INCLUDE_DIR})
  target_compile_options(${_target} PRIVATE ${LDE_WARNINGS} ${LDE_SANITIZE_FLAGS})
  target_link_options(${_target} PUBLIC ${LDE_SANITIZE_FLAGS})
  # nlohmann-json is header-only; io's public headers use it (detections keep extra keys).
  set(_deps)
  foreach(d IN LISTS LDE_DEPS_${m})
    # A module that has no sources yet has no target; skip it instead of linking "-llde_x".
    if(d MATCHES "^lde_" AND NOT TARGET ${d})
      continue()
    endif()
    list(APPEND _deps ${d})
  endforeach()
  target_link_libraries(${_target} PUBLIC ${_deps} nlohmann_json::nlohmann_json)
  target_link_libraries(lde_core INTERFACE ${_target})
  set_property(GLOBAL APPEND PROPERTY LDE_MODULE_TARGETS ${_target})
endforeach()

# ---------------------------------------------------------------------------------------------
# lde_nn: the LibTorch modules, with a precompiled header for torch.
if(LDE_WITH_TORCH)
  find_package(Torch REQUIRED)
  file(GLOB _nn_sources CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/nn/*.cpp)
  add_library(lde_nn STATIC ${_nn_sources})
  add_library(lde::nn ALIAS lde_nn)
  target_link_libraries(lde_nn PUBLIC lde_core ${TORCH_LIBRARIES} PRIVATE yaml-cpp)
  target_compile_options(lde_nn PRIVATE ${LDE_WARNINGS})
  # ATen's at::parallel_for is inline and runs in parallel only where _OPENMP is defined (its
  # ParallelOpenMP.h; Debian's LibTorch is built with OpenMP, AT_PARALLEL_OPENMP): without
  # -fopenmp our own kernels (the PFN's segment max) ran on one thread. Same libgomp as LibTorch's.
  find_package(OpenMP REQUIRED COMPONENTS CXX)
  target_link_libraries(lde_nn PRIVATE OpenMP::OpenMP_CXX)
  target_precompile_headers(lde_nn PUBLIC ${CMAKE_SOURCE_DIR}/include/lde/nn/torch_pch.hpp)
  # The profiles of the source tree, for a build folder outside it (src/nn/config.cpp only, so
  # that the other torch files keep their flags and their ccache entries).
  set_property(SOURCE ${CMAKE_SOURCE_DIR}/src/nn/config.cpp APPEND PROPERTY
               COMPILE_DEFINITIONS LDE_SOURCE_CONFIG_DIR="${CMAKE_SOURCE_DIR}/configs")
  # Debian's LibTorch logs through glog (libc10 links it): src/nn/torch_log.cpp initialises it
  # quietly and sinks it into lde::log(). A LibTorch built without glog needs none.
  find_package(glog CONFIG QUIET)
  if(glog_FOUND)
    target_link_libraries(lde_nn PRIVATE glog::glog)
  endif()

  # Data-parallel training (src/nn/distributed.cpp): c10d's ProcessGroupGloo, which Debian's LibTorch
  # exports and links against Debian's libgloo.so.0; its header includes Gloo's, which come with
  # libgloo-dev (the same gloo snapshot). Optional: without them the build works and distributed
  # options fail with a clear error.
  find_path(LDE_GLOO_INCLUDE_DIR gloo/config.h)
  find_library(LDE_GLOO_LIBRARY gloo)
  find_file(LDE_C10D_GLOO_HEADER torch/csrc/distributed/c10d/ProcessGroupGloo.hpp PATHS ${TORCH_INCLUDE_DIRS})
  if(LDE_GLOO_INCLUDE_DIR AND LDE_GLOO_LIBRARY AND LDE_C10D_GLOO_HEADER)
    set(LDE_HAVE_GLOO ON)
    # Per source, not on the target: the torch PCH (and ccache) of every other file stays as it is.
    set_source_files_properties(${CMAKE_SOURCE_DIR}/src/nn/distributed.cpp
                                PROPERTIES COMPILE_DEFINITIONS LDE_HAVE_GLOO=1)
    target_link_libraries(lde_nn PRIVATE ${LDE_GLOO_LIBRARY})
    message(STATUS "Distributed training: c10d/Gloo (${LDE_GLOO_LIBRARY})")
  else()
    set(LDE_HAVE_GLOO OFF)
    message(STATUS "Distributed training: off (no libgloo-dev headers; see scripts/setup.sh)")
  endif()

  # adapt (the methods, src/adapt/methods/*) over nn, and experiment (the runner) over adapt and
  # the torch-free pipeline: each its own library, so the layering is the build's, not a habit.
  file(GLOB_RECURSE _adapt_sources CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/adapt/*.cpp)
  add_library(lde_adapt STATIC ${_adapt_sources})
  # lde_nn's torch PCH is reused only by targets compiled with the same flags: OpenMP's -fopenmp
  # (it defines _REENTRANT) included, or GCC ignores it and every file parses torch in full.
  target_link_libraries(lde_adapt PUBLIC lde_nn PRIVATE OpenMP::OpenMP_CXX)
  target_compile_options(lde_adapt PRIVATE ${LDE_WARNINGS} ${LDE_DESIGNATED_INIT})
  target_precompile_headers(lde_adapt REUSE_FROM lde_nn)
  file(GLOB _experiment_sources CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/experiment/*.cpp)
  add_library(lde_experiment STATIC ${_experiment_sources})
  target_link_libraries(lde_experiment PUBLIC lde_adapt lde_pipeline PRIVATE yaml-cpp OpenMP::OpenMP_CXX)
  target_compile_options(lde_experiment PRIVATE ${LDE_WARNINGS} ${LDE_DESIGNATED_INIT})
  target_precompile_headers(lde_experiment REUSE_FROM lde_nn)
endif()

# ---------------------------------------------------------------------------------------------
# The lde command line: apps/lde/*.cpp always, apps/lde/nn/*.cpp (torch commands) when torch is on.
file(GLOB _cli_sources CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/apps/lde/*.cpp)
if(LDE_WITH_TORCH)
  # apps/lde/*.cpp never include LibTorch (they build without it): loading its ~600 MB PCH made
  # each of them as slow to compile as a torch file.
  set_source_files_properties(${_cli_sources} PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
  file(GLOB _cli_nn_sources CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/apps/lde/nn/*.cpp)
  list(APPEND _cli_sources ${_cli_nn_sources})
endif()
add_executable(lde ${_cli_sources})
target_compile_options(lde PRIVATE ${LDE_WARNINGS} ${LDE_SANITIZE_FLAGS})
target_link_libraries(lde PRIVATE lde_core CLI11::CLI11 yaml-cpp nlohmann_json::nlohmann_json)
if(LDE_WITH_TORCH)
  target_link_libraries(lde PRIVATE lde_experiment)
  target_compile_definitions(lde PRIVATE LDE_WITH_TORCH=1)
  # Its own torch PCH: REUSE_FROM lde_nn is rejected by GCC (-fPIC library vs -fPIE executable:
  # "created and used with different settings of -fpie"), so every TU parsed torch in full.
  target_precompile_headers(lde PRIVATE ${CMAKE_SOURCE_DIR}/include/lde/nn/torch_pch.hpp)
  if(LDE_HAVE_GLOO)
    set_source_files_properties(${CMAKE_SOURCE_DIR}/apps/lde/cmd_launch.cpp
                                PROPERTIES COMPILE_DEFINITIONS LDE_HAVE_GLOO=1)
  endif()
endif()

# Installed like a C++ tool: PREFIX/bin/lde, PREFIX/share/lde/{configs,models}; lde finds its
# profiles there (src/nn/config.cpp), lde experiment the shipped models beside the configs.
include(GNUInstallDirs)
install(TARGETS lde RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY ${CMAKE_SOURCE_DIR}/configs/ DESTINATION ${CMAKE_INSTALL_DATADIR}/lde/configs)
install(DIRECTORY ${CMAKE_SOURCE_DIR}/models/ DESTINATION ${CMAKE_INSTALL_DATADIR}/lde/models)

# ---------------------------------------------------------------------------------------------
if(LDE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(LDE_BUILD_TESTS OR LDE_BUILD_FUZZ)
  add_subdirectory(fuzz)  # libFuzzer harnesses and/or their regression runs over fuzz/corpus
endif()
if(LDE_BUILD_BENCH)
  add_subdirectory(bench)
endif()
