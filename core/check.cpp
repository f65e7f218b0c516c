// Out-of-line part of KG_CHECK, so that the macro stays small at every call site.
#include "core/check.h"

#include <cstring>

namespace kg::detail {

void throw_error(const char* file, int line, const std::string& msg) {
  const char* base = std::strstr(file, "kgpose/");
  std::string where = base ? base + 7 : file;
  throw Error(msg + " (at " + where + ":" + std::to_string(line) + ")");
}

}  // namespace kg::detail
