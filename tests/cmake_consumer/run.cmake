# ctest's cmake_consumer test: install dse's development component (headers, libdse_core,
# dseConfig.cmake) from the build tree into a scratch prefix, configure and build the consumer
# project against it with find_package(dse), then plan one cycle of a test scenario.
# -D: DSE_BUILD_DIR, DSE_SOURCE_DIR, WORK_DIR, SCENARIO, GENERATOR
foreach(var DSE_BUILD_DIR DSE_SOURCE_DIR WORK_DIR SCENARIO GENERATOR)
  if(NOT DEFINED ${var})
    message(FATAL_ERROR "run.cmake: -D${var}=... is required")
  endif()
endforeach()

function(step)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc)
  if(NOT rc EQUAL 0)
    string(REPLACE ";" " " cmd "${ARGN}")
    message(FATAL_ERROR "cmake_consumer: `${cmd}` failed (${rc})")
  endif()
endfunction()

file(REMOVE_RECURSE ${WORK_DIR})
step(${CMAKE_COMMAND} --install ${DSE_BUILD_DIR} --component dse_dev --prefix ${WORK_DIR}/prefix)
# Under scikit-build-core the package sits inside the Python package (site-packages/dse).
file(GLOB_RECURSE config ${WORK_DIR}/prefix/*/dseConfig.cmake)
if(NOT config)
  message(FATAL_ERROR "cmake_consumer: no dseConfig.cmake installed under ${WORK_DIR}/prefix")
endif()
list(GET config 0 config)
get_filename_component(dse_DIR ${config} DIRECTORY)
message(STATUS "cmake_consumer: dse_DIR=${dse_DIR}")
step(${CMAKE_COMMAND} -S ${DSE_SOURCE_DIR}/tests/cmake_consumer -B ${WORK_DIR}/build
     -G ${GENERATOR} -DCMAKE_BUILD_TYPE=Release -Ddse_DIR=${dse_DIR})
step(${CMAKE_COMMAND} --build ${WORK_DIR}/build)
step(${WORK_DIR}/build/plan_one_cycle ${SCENARIO})
