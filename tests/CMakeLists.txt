# One GoogleTest binary per module (tests/<module>/*.cpp -> test_<module>), registered with CTest.
find_package(GTest REQUIRED)
include(GoogleTest)

set(LDE_TEST_DATA_DIR ${CMAKE_CURRENT_SOURCE_DIR}/fixtures)

function(lde_module_tests module)
  file(GLOB _s CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/*.cpp)
  if(NOT _s)
    return()
  endif()
  add_executable(test_${module} ${_s})
  target_compile_options(test_${module} PRIVATE ${LDE_WARNINGS} ${LDE_SANITIZE_FLAGS})
  target_compile_definitions(test_${module} PRIVATE
    LDE_TEST_DATA_DIR="${LDE_TEST_DATA_DIR}"
    LDE_BINARY_DIR="${CMAKE_BINARY_DIR}"
    LDE_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
  target_link_libraries(test_${module} PRIVATE ${ARGN} GTest::gtest GTest::gtest_main GTest::gmock
                        nlohmann_json::nlohmann_json yaml-cpp)
  gtest_discover_tests(test_${module} DISCOVERY_TIMEOUT 60 PROPERTIES LABELS ${module})
endfunction()

foreach(m IN LISTS LDE_CORE_MODULES)
  if(m STREQUAL "core")
    lde_module_tests(core lde_core_module)
  elseif(TARGET lde_${m})
    lde_module_tests(${m} lde_${m})
  else()
    lde_module_tests(${m} lde_core)
  endif()
endforeach()

if(LDE_WITH_TORCH)
  foreach(m IN LISTS LDE_NN_MODULES)
    if(TARGET lde_${m})
      lde_module_tests(${m} lde_${m})  # lde_adapt, lde_experiment: each module's own library
    else()
      lde_module_tests(${m} lde_nn)
    endif()
    if(TARGET test_${m})
      if(NOT m STREQUAL "nn")
        target_compile_options(test_${m} PRIVATE ${LDE_DESIGNATED_INIT})  # see the top CMakeLists.txt
      endif()
      # Own PCH: GCC rejects lde_nn's (-fPIC) in an executable (-fPIE).
      target_precompile_headers(test_${m} PRIVATE ${CMAKE_SOURCE_DIR}/include/lde/nn/torch_pch.hpp)
      # LibTorch's glog lines and c10 warnings into lde::log(), as in the lde command line.
      target_sources(test_${m} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/common/torch_logging_env.cpp)
    endif()
  endforeach()
endif()

# The CLI end to end (smoke tests): tests/cli/*.sh, each run with the lde binary as $1 and the
# fixture root tests/fixtures as $2.
file(GLOB _cli_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cli/*.sh)
foreach(t IN LISTS _cli_tests)
  get_filename_component(_name ${t} NAME_WE)
  # nn_*.sh exercise the torch commands (train, detect, ...): only when they are built.
  if(_name MATCHES "^nn_" AND NOT LDE_WITH_TORCH)
    continue()
  endif()
  add_test(NAME cli.${_name} COMMAND bash ${t} $<TARGET_FILE:lde> ${LDE_TEST_DATA_DIR})
  # Exit 77: skipped (e.g. full_disk.sh where no tmpfs can be mounted), reported as such by CTest.
  set_tests_properties(cli.${_name} PROPERTIES LABELS cli SKIP_RETURN_CODE 77)
endforeach()
