cmake_minimum_required(VERSION 3.18)
project(dse VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(DSE_BUILD_TESTS "Build the GoogleTest suite (ctest)" OFF)
if(DEFINED SKBUILD)
  set(DSE_PYTHON_DEFAULT ON)
else()
  set(DSE_PYTHON_DEFAULT OFF)
endif()
option(DSE_BUILD_PYTHON "Build the pybind11 extension dse._core" ${DSE_PYTHON_DEFAULT})

# `make sanitize`: every target (core, reward loader, executables, extension, tests) built with
# AddressSanitizer + UndefinedBehaviorSanitizer; any report fails the run.
option(DSE_SANITIZE "Build with -fsanitize=address,undefined (make sanitize)" OFF)
if(DSE_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all
                      -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=address,undefined)
  set(CMAKE_INTERPROCEDURAL_OPTIMIZATION OFF)
endif()
# `make fuzz`: the libFuzzer targets of tests/fuzz; every target instrumented for libFuzzer's
# coverage feedback (needs clang).
option(DSE_FUZZ "Build the libFuzzer targets of tests/fuzz (needs clang)" OFF)
if(DSE_FUZZ)
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=all
                      -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=address,undefined)
endif()

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
# Where the CMake package's files go below the install prefix: a wheel keeps them inside the
# Python package (site-packages/dse/...), a plain `cmake --install` at the prefix's root.
if(DEFINED SKBUILD)
  set(DSE_DEV_PREFIX dse/)
else()
  set(DSE_DEV_PREFIX "")
endif()
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
include(DseOpenCV)  # OpenCV core + imgproc only (Debian ships no CMake config without libopencv-dev)
find_package(Threads REQUIRED)

# --- the core library: everything the planner is ---
add_library(dse_core STATIC
  cpp/src/types.cpp
  cpp/src/check.cpp
  cpp/src/json_file.cpp
  cpp/src/geometry.cpp
  cpp/src/road_model.cpp
  cpp/src/scenario.cpp
  cpp/src/predictor.cpp
  cpp/src/footprint.cpp
  cpp/src/feature_maps.cpp
  cpp/src/map_prefetcher.cpp
  cpp/src/vehicle_model.cpp
  cpp/src/policy_tree.cpp
  cpp/src/thread_pool.cpp
  cpp/src/features.cpp
  cpp/src/planner.cpp
  cpp/src/demonstration.cpp
  cpp/src/closed_loop.cpp
  cpp/src/reward_model.cpp
  cpp/src/situation.cpp
)
target_include_directories(dse_core PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/cpp/include>
                                           $<INSTALL_INTERFACE:${DSE_DEV_PREFIX}${CMAKE_INSTALL_INCLUDEDIR}>)
set_target_properties(dse_core PROPERTIES EXPORT_NAME core)
if(DSE_SANITIZE)
  # A sanitized libdse_core needs the sanitizer runtimes in whatever links it, the CMake
  # package's consumers included.
  target_link_options(dse_core INTERFACE -fsanitize=address,undefined)
endif()
target_link_libraries(dse_core PUBLIC Eigen3::Eigen dse::opencv nlohmann_json::nlohmann_json
                                      Threads::Threads)
target_compile_options(dse_core PRIVATE -Wall -Wextra -Wpedantic)
# Its sources reuse helper names in anonymous namespaces: never one unity translation unit
# (CMAKE_UNITY_BUILD=ON; the bindings are built as two, below).
set_target_properties(dse_core PROPERTIES UNITY_BUILD OFF)
# The hot loop is arithmetic-bound: let the compiler vectorise, but keep IEEE semantics (no
# -ffast-math: NaN checks must keep working).
target_compile_options(dse_core PRIVATE $<$<CONFIG:Release>:-O3>)
# `#pragma omp simd` (the vectorised rollout's loops over sibling policies) without OpenMP's
# runtime: the pragma only tells the vectoriser the lanes are independent.
# Clang (the fuzz build) at -O1 does not vectorise them and says so per loop: not a defect.
target_compile_options(dse_core PRIVATE -fopenmp-simd $<$<CXX_COMPILER_ID:Clang>:-Wno-pass-failed>)
target_compile_definitions(dse_core PUBLIC DSE_VERSION="${PROJECT_VERSION}")

# --- reward model files: JSON models, and TorchScript encoders through libtorch ---
# libtorch comes from the torch wheel of the Python that builds us (torch.utils.cmake_prefix_path);
# only dse_reward links it, never dse_core or the Python extension. AUTO (the default) builds the
# TorchScript runtime when that Python has torch and leaves it out otherwise (an isolated
# `pip install .` has no torch: the planner and JSON reward models work, a .pt model is refused
# with a message); ON requires libtorch, OFF never looks for it.
set(DSE_WITH_TORCH AUTO CACHE STRING "TorchScript encoders in dse-plan / dse-infer: AUTO, ON, OFF")
set_property(CACHE DSE_WITH_TORCH PROPERTY STRINGS AUTO ON OFF)
if(NOT DSE_WITH_TORCH STREQUAL "OFF")
  # The Python that builds us; with the extension's components, which pybind11 reuses.
  if(DSE_BUILD_PYTHON)
    find_package(Python COMPONENTS Interpreter Development.Module REQUIRED)
  else()
    find_package(Python COMPONENTS Interpreter)
  endif()
  if(NOT Torch_DIR AND Python_Interpreter_FOUND)
    execute_process(
      COMMAND ${Python_EXECUTABLE} -c "import torch.utils; print(torch.utils.cmake_prefix_path)"
      OUTPUT_VARIABLE DSE_TORCH_PREFIX OUTPUT_STRIP_TRAILING_WHITESPACE
      RESULT_VARIABLE DSE_TORCH_RC ERROR_QUIET)
    if(DSE_TORCH_RC EQUAL 0)
      list(APPEND CMAKE_PREFIX_PATH ${DSE_TORCH_PREFIX})
    endif()
  endif()
  find_package(Torch CONFIG QUIET)
  if(Torch_FOUND)
    set(DSE_WITH_TORCH ON)
  elseif(DSE_WITH_TORCH STREQUAL "ON")
    message(FATAL_ERROR "DSE_WITH_TORCH=ON: libtorch not found (install torch==2.13.0 into the "
                        "Python that builds dse, or configure with -DDSE_WITH_TORCH=AUTO or OFF)")
  else()
    message(STATUS "dse: no libtorch (Python: ${Python_EXECUTABLE}): building without the "
                   "TorchScript encoder runtime (JSON reward models only)")
    set(DSE_WITH_TORCH OFF)
  endif()
endif()
if(DSE_WITH_TORCH AND NOT Python_Interpreter_FOUND)
  message(FATAL_ERROR "DSE_WITH_TORCH=ON needs the Python whose torch wheel holds libtorch (its "
                      "RPATH is computed from that Python's layout): -DPython_EXECUTABLE=...")
endif()
if(DSE_WITH_TORCH)
  message(STATUS "dse: TorchScript encoder runtime with libtorch ${Torch_VERSION} (${Torch_DIR})")
  # dse-plan / dse-infer find libtorch relative to themselves: installed into a Python
  # environment's scripts directory (bin), next to the torch wheel in its platlib; never an
  # absolute path into the builder's environment.
  execute_process(
    COMMAND ${Python_EXECUTABLE} -c
            "import os, sysconfig; print(os.path.relpath(sysconfig.get_path('platlib'), sysconfig.get_path('scripts')))"
    OUTPUT_VARIABLE DSE_SCRIPTS_TO_PLATLIB OUTPUT_STRIP_TRAILING_WHITESPACE
    RESULT_VARIABLE DSE_RELPATH_RC)
  if(NOT DSE_RELPATH_RC EQUAL 0)
    message(FATAL_ERROR "dse: could not ask ${Python_EXECUTABLE} for its platlib directory")
  endif()
  set(DSE_TORCH_RPATH "$ORIGIN/${DSE_SCRIPTS_TO_PLATLIB}/torch/lib")
endif()
# The encoder files of the reward-model tests (TorchScript and AOTInductor), written by the
# Python (and torch) that builds us. The test executables do not wait for this long
# single-threaded step (an AOTInductor compile): they compile beside it, and ctest runs after
# the whole build.
set(DSE_TEST_ENCODERS ${CMAKE_CURRENT_BINARY_DIR}/test_encoders)
if(DSE_BUILD_TESTS AND DSE_WITH_TORCH)
  add_custom_command(
    OUTPUT ${DSE_TEST_ENCODERS}/good.pt
    COMMAND ${Python_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/tests/cpp/make_test_encoders.py
            ${DSE_TEST_ENCODERS}
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/cpp/make_test_encoders.py
    COMMENT "Test encoders (TorchScript, AOTInductor)")
  add_custom_target(dse_test_encoders ALL DEPENDS ${DSE_TEST_ENCODERS}/good.pt)
endif()
# zlib: the CRC-32 check of every member of an encoder archive before libtorch reads it.
find_package(ZLIB REQUIRED)
add_library(dse_reward STATIC cpp/src/reward_loader.cpp cpp/src/zip_archive.cpp)
target_link_libraries(dse_reward PUBLIC dse_core PRIVATE ZLIB::ZLIB)
set_target_properties(dse_reward PROPERTIES EXPORT_NAME reward)
target_compile_options(dse_reward PRIVATE -Wall -Wextra -Wpedantic)
if(DSE_WITH_TORCH)
  target_sources(dse_reward PRIVATE cpp/src/torchscript_runtime.cpp cpp/src/aoti_runtime.cpp)
  target_compile_definitions(dse_reward PRIVATE DSE_WITH_TORCH)
  target_link_libraries(dse_reward PRIVATE ${TORCH_LIBRARIES})
endif()

# --- the executables ---
add_executable(dse-plan cpp/apps/dse_plan.cpp)
target_link_libraries(dse-plan PRIVATE dse_reward CLI11::CLI11)
add_executable(dse-infer cpp/apps/dse_infer.cpp)
target_link_libraries(dse-infer PRIVATE dse_reward CLI11::CLI11)
# Their own code is argument parsing and file output around dse_core and dse_reward (built at
# -O3: the planner, the closed loop, the encoder runtimes); -O1 builds them in about 60 % of
# the time (CLI11 and nlohmann/json are header-only templates).
target_compile_options(dse-plan PRIVATE $<$<CONFIG:Release>:-O1>)
target_compile_options(dse-infer PRIVATE $<$<CONFIG:Release>:-O1>)
if(DSE_WITH_TORCH)
  set_target_properties(dse-plan dse-infer PROPERTIES INSTALL_RPATH "${DSE_TORCH_RPATH}")
endif()

# --- the Python extension ---
if(DSE_BUILD_PYTHON)
  set(PYBIND11_FINDPYTHON ON)
  find_package(pybind11 CONFIG REQUIRED)
  # No link-time optimisation of the bindings (pybind11_add_module's default when this is not
  # set): they are thin wrappers, the hot loop is dse_core's, compiled without it; LTO doubled
  # the extension's build (about 180 s of CPU on this machine's 2 cores, 40 s of it in the
  # serial link).
  set(CMAKE_INTERPROCEDURAL_OPTIMIZATION OFF)
  pybind11_add_module(_core
    bindings/module.cpp
    bindings/geometry.cpp
    bindings/road_model.cpp
    bindings/scenario.cpp
    bindings/feature_maps.cpp
    bindings/vehicle_model.cpp
    bindings/policy_tree.cpp
    bindings/features.cpp
    bindings/planner.cpp
    bindings/demonstration.cpp
    bindings/reward_model.cpp
    bindings/situation.cpp
    bindings/footprint.cpp
    bindings/closed_loop.cpp
  )
  target_link_libraries(_core PRIVATE dse_core)
  # The binding files share pybind11's heavy headers: two unity translation units (batches of
  # 8) parse them twice instead of 14 times.
  set_target_properties(_core PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 8)
  install(TARGETS _core DESTINATION dse COMPONENT dse_python)
  if(DEFINED SKBUILD_SCRIPTS_DIR)
    install(TARGETS dse-plan dse-infer DESTINATION ${SKBUILD_SCRIPTS_DIR} COMPONENT dse_python)
  endif()
else()
  install(TARGETS dse-plan dse-infer DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT dse_python)
endif()

# --- the CMake package (component dse_dev): headers, libdse_core / libdse_reward, dseConfig ---
# `cmake --install BUILD --component dse_dev --prefix P`, then find_package(dse) with
# CMAKE_PREFIX_PATH=P gives dse::core and dse::reward. A wheel carries the same files inside the
# Python package (site-packages/dse/include, lib, lib/cmake/dse): `dse.cmake_dir()` names it.
set(DSE_CMAKE_DIR ${DSE_DEV_PREFIX}${CMAKE_INSTALL_LIBDIR}/cmake/dse)
install(DIRECTORY cpp/include/dse DESTINATION ${DSE_DEV_PREFIX}${CMAKE_INSTALL_INCLUDEDIR}
        COMPONENT dse_dev FILES_MATCHING PATTERN "*.hpp")
install(TARGETS dse_core dse_reward EXPORT dseTargets
        ARCHIVE DESTINATION ${DSE_DEV_PREFIX}${CMAKE_INSTALL_LIBDIR} COMPONENT dse_dev)
install(EXPORT dseTargets NAMESPACE dse:: DESTINATION ${DSE_CMAKE_DIR} COMPONENT dse_dev)
configure_package_config_file(cmake/dseConfig.cmake.in ${CMAKE_CURRENT_BINARY_DIR}/dseConfig.cmake
                              INSTALL_DESTINATION ${DSE_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/dseConfigVersion.cmake
                                 COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/dseConfig.cmake
              ${CMAKE_CURRENT_BINARY_DIR}/dseConfigVersion.cmake cmake/DseOpenCV.cmake
        DESTINATION ${DSE_CMAKE_DIR} COMPONENT dse_dev)

# --- fuzz targets (`make fuzz`: clang's libFuzzer, with ASan + UBSan) ---
if(DSE_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "DSE_FUZZ needs clang (CXX=clang++), got ${CMAKE_CXX_COMPILER_ID}")
  endif()
  foreach(target json_text scenario reward_json reward_meta)
    add_executable(fuzz_${target} tests/fuzz/fuzz_${target}.cpp)
    target_link_libraries(fuzz_${target} PRIVATE dse_core)
    target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
  endforeach()
endif()

# --- tests ---
if(DSE_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  # One GoogleTest executable per tests/cpp/<x>_test.cpp, mirroring cpp/include/dse/<x>.hpp.
  file(GLOB DSE_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/cpp/*_test.cpp)
  # The test code itself is built at -O1 against the -O3 libraries (the code under test), and
  # the headers every test includes (GoogleTest, gmock, Eigen, nlohmann/json) are precompiled
  # once and shared: together about half the build time of the suite on 2 cores.
  set(DSE_TEST_PCH_OWNER "")
  foreach(source ${DSE_TEST_SOURCES})
    get_filename_component(name ${source} NAME_WE)
    add_executable(${name} ${source})
    target_compile_options(${name} PRIVATE $<$<CONFIG:Release>:-O1>)
    if(DSE_TEST_PCH_OWNER)
      target_precompile_headers(${name} REUSE_FROM ${DSE_TEST_PCH_OWNER})
    else()
      target_precompile_headers(${name} PRIVATE <gtest/gtest.h> <gmock/gmock.h> <Eigen/Core>
                                <nlohmann/json.hpp> <string> <vector>)
      set(DSE_TEST_PCH_OWNER ${name})
    endif()
    # Only the tests of the reward loader and the encoder files link dse_reward (and so load
    # libtorch, about 0.5 s per test process); the rest start in milliseconds.
    if(name MATCHES "^(reward_model|zip_archive|dse_plan)_test$")
      target_link_libraries(${name} PRIVATE dse_reward)
    else()
      target_link_libraries(${name} PRIVATE dse_core)
    endif()
    target_link_libraries(${name} PRIVATE GTest::gtest GTest::gmock GTest::gtest_main)
    # Unit tests of internal headers (cpp/src/*_internal.hpp) include them from the sources.
    target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/cpp/src)
    target_compile_definitions(${name} PRIVATE
      DSE_TEST_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/tests/data"
      DSE_PLAN_EXE="$<TARGET_FILE:dse-plan>"
      DSE_INFER_EXE="$<TARGET_FILE:dse-infer>"
      DSE_TEST_ENCODER_DIR="${DSE_TEST_ENCODERS}"
      DSE_WITH_TORCH_BUILD=$<BOOL:${DSE_WITH_TORCH}>)
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
  endforeach()
  # The CMake package seen from outside: install it, build tests/cmake_consumer against it with
  # find_package(dse), plan one cycle.
  add_test(NAME cmake_consumer
    COMMAND ${CMAKE_COMMAND} -DDSE_BUILD_DIR=${CMAKE_BINARY_DIR}
            -DDSE_SOURCE_DIR=${CMAKE_CURRENT_SOURCE_DIR}
            -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/cmake_consumer
            -DSCENARIO=${CMAKE_CURRENT_SOURCE_DIR}/tests/data/straight.json
            -DGENERATOR=${CMAKE_GENERATOR}
            -P ${CMAKE_CURRENT_SOURCE_DIR}/tests/cmake_consumer/run.cmake)
  set_tests_properties(cmake_consumer PROPERTIES TIMEOUT 300)
endif()
