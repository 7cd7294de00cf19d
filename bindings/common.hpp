// Helpers shared by the binding files: numpy argument checking with clear ValueErrors, and
// arrays that view memory owned by a Python object.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cmath>
#include <string>
#include <vector>

#include "dse/types.hpp"

namespace dse::bindings {

namespace py = pybind11;

namespace detail {

/// `obj` as a numpy array of a dtype kind in `kinds` ("fiu": real numeric, "biu": a mask) and
/// `shape` (-1 = any). Raises ValueError "<where>: <name> must ..., got ...".
inline py::array checked_array(const py::handle& obj, const char* where, const char* name,
                               const std::vector<py::ssize_t>& shape, const std::string& kinds,
                               const char* what) {
  py::array arr = py::array::ensure(obj);
  if (!arr) {
    throw py::value_error(std::string(where) + ": " + name + " must be an array, got " +
                          std::string(py::str(py::type::of(obj).attr("__name__"))));
  }
  if (kinds.find(arr.dtype().kind()) == std::string::npos) {
    throw py::value_error(std::string(where) + ": " + name + " must be " + what + ", got dtype " +
                          std::string(py::str(arr.dtype())));
  }
  auto shape_str = [](const std::vector<py::ssize_t>& s, bool wildcard) {
    std::string out = "(";
    for (size_t i = 0; i < s.size(); ++i) {
      out += (wildcard && s[i] < 0) ? std::string("N") : std::to_string(s[i]);
      if (s.size() == 1 || i + 1 < s.size()) out += i + 1 < s.size() ? ", " : ",";
    }
    return out + ")";
  };
  std::vector<py::ssize_t> got(arr.shape(), arr.shape() + arr.ndim());
  bool ok = static_cast<size_t>(arr.ndim()) == shape.size();
  for (size_t i = 0; ok && i < shape.size(); ++i) ok = shape[i] < 0 || shape[i] == got[i];
  if (!ok) {
    throw py::value_error(std::string(where) + ": " + name + " must have shape " +
                          shape_str(shape, true) + ", got " + shape_str(got, false));
  }
  return arr;
}

}  // namespace detail

/// Converts `obj` to a C-contiguous array of T (default float64) of `shape.size()` dims,
/// checking the dtype is real and each fixed dimension (-1 = any). Raises ValueError
/// "<where>: <name> must ..., got ...".
template <class T = double>
py::array_t<T, py::array::c_style> as_array(const py::handle& obj, const char* where,
                                            const char* name,
                                            const std::vector<py::ssize_t>& shape) {
  const py::array arr =
      detail::checked_array(obj, where, name, shape, "fiu", "a real numeric array");
  return py::array_t<T, py::array::c_style | py::array::forcecast>::ensure(arr);
}

/// Converts a mask `obj` (bool or integer, nonzero = true) to a C-contiguous uint8 array of 0/1
/// with `shape` (-1 = any). Raises ValueError as as_array().
inline py::array_t<uint8_t, py::array::c_style> as_mask(const py::handle& obj, const char* where,
                                                        const char* name,
                                                        const std::vector<py::ssize_t>& shape) {
  const py::array arr =
      detail::checked_array(obj, where, name, shape, "biu", "a bool or integer array");
  return py::array_t<uint8_t, py::array::c_style | py::array::forcecast>::ensure(
      arr.attr("astype")("bool"));
}

/// Raises ValueError naming the first non-finite entry of `arr`.
template <class T>
void require_finite(const py::array_t<T, py::array::c_style>& arr, const char* where,
                    const char* name) {
  const T* p = arr.data();
  for (py::ssize_t i = 0; i < arr.size(); ++i) {
    if (!std::isfinite(p[i])) {
      throw py::value_error(std::string(where) + ": " + name + " must be finite, got " +
                            format_value(p[i]) + " at flat index " + std::to_string(i));
    }
  }
}

/// A numpy view of `count` elements of `data` with `shape`, kept alive by `owner`.
template <class T>
py::array_t<T> view(const T* data, const std::vector<py::ssize_t>& shape, py::handle owner) {
  return py::array_t<T>(shape, data, owner);
}

}  // namespace dse::bindings
