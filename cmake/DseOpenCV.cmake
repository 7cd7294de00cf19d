# Provides the imported target dse::opencv (OpenCV core + imgproc).
# Debian's libopencv-imgproc-dev carries headers and libraries but no CMake package config (that
# comes with the 245-package libopencv-dev), so fall back to finding the files directly.
find_package(OpenCV QUIET COMPONENTS core imgproc)
if(OpenCV_FOUND)
  add_library(dse::opencv INTERFACE IMPORTED)
  target_link_libraries(dse::opencv INTERFACE opencv_core opencv_imgproc)
  target_include_directories(dse::opencv INTERFACE ${OpenCV_INCLUDE_DIRS})
else()
  find_path(DSE_OPENCV_INCLUDE opencv2/core.hpp PATH_SUFFIXES opencv4)
  find_path(DSE_OPENCV_ARCH_INCLUDE opencv2/cvconfig.h
            PATHS /usr/include/${CMAKE_LIBRARY_ARCHITECTURE} PATH_SUFFIXES opencv4)
  find_library(DSE_OPENCV_CORE opencv_core)
  find_library(DSE_OPENCV_IMGPROC opencv_imgproc)
  if(NOT DSE_OPENCV_INCLUDE OR NOT DSE_OPENCV_CORE OR NOT DSE_OPENCV_IMGPROC)
    message(FATAL_ERROR "OpenCV core + imgproc not found: apt-get install libopencv-imgproc-dev "
                        "(see debian-deps.txt)")
  endif()
  add_library(dse::opencv INTERFACE IMPORTED)
  target_include_directories(dse::opencv INTERFACE ${DSE_OPENCV_INCLUDE})
  if(DSE_OPENCV_ARCH_INCLUDE)
    target_include_directories(dse::opencv INTERFACE ${DSE_OPENCV_ARCH_INCLUDE})
  endif()
  target_link_libraries(dse::opencv INTERFACE ${DSE_OPENCV_IMGPROC} ${DSE_OPENCV_CORE})
  message(STATUS "OpenCV: ${DSE_OPENCV_CORE}, ${DSE_OPENCV_IMGPROC}")
endif()
