// Helpers shared by the binding files: numpy argument checking with clear ValueErrors, and
// arrays that view memory owned by a Python object.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <string>
#include <vector>

#include "dse/types.hpp"

namespace dse::bindings {

namespace py = pybind11;

/// Converts `obj` to a C-contiguous float64 array of `ndim` dims, checking the dtype is real and
/// each fixed dimension (-1 = any). Raises ValueError "<where>: <name> must ..., got ...".
inline py::array_t<double, py::array::c_style> as_array(const py::handle& obj, const char* where,
                                                        const char* name,
                                                        const std::vector<py::ssize_t>& shape) {
  py::array arr = py::array::ensure(obj);
  if (!arr) {
    throw py::value_error(std::string(where) + ": " + name + " must be an array, got " +
                          std::string(py::str(py::type::of(obj).attr("__name__"))));
  }
  const char kind = arr.dtype().kind();
  if (kind != 'f' && kind != 'i' && kind != 'u') {
    throw py::value_error(std::string(where) + ": " + name +
                          " must be a real numeric array, got dtype " +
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
  return py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(arr);
}

/// Raises ValueError naming the first non-finite entry of `arr`.
inline void require_finite(const py::array_t<double, py::array::c_style>& arr, const char* where,
                           const char* name) {
  const double* p = arr.data();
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
