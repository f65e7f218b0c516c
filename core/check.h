// KG_CHECK and kg::Error: the one way kgpose reports bad input or misuse (an exception naming what was
// wrong).
#pragma once

#include <sstream>
#include <stdexcept>
#include <string>

namespace kg {

/// Every error kgpose throws on bad input or misuse. what() names the thing that was wrong (file, key,
/// shape) and what was expected; with the environment variable KG_DEBUG_ERRORS set (not "0") the source
/// location is appended for bug reports.
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

namespace detail {
template <typename... Args>
std::string str_cat(const Args&... args) {
  std::ostringstream os;
  (os << ... << args);
  return os.str();
}
[[noreturn]] void throw_error(const char* file, int line, const std::string& msg);
}  // namespace detail

/// Concatenates any streamable arguments into a string.
template <typename... Args>
std::string str(const Args&... args) {
  return detail::str_cat(args...);
}

}  // namespace kg

/// KG_CHECK(cond, parts...): throws kg::Error("parts...") when cond is false (" (at file:line)" appended with
/// KG_DEBUG_ERRORS).
#define KG_CHECK(cond, ...)                                                             \
  do {                                                                                  \
    if (!(cond)) ::kg::detail::throw_error(__FILE__, __LINE__, ::kg::str(__VA_ARGS__)); \
  } while (0)

/// KG_FAIL(parts...): throws unconditionally.
#define KG_FAIL(...) ::kg::detail::throw_error(__FILE__, __LINE__, ::kg::str(__VA_ARGS__))
