// Out-of-line part of KG_CHECK, so that the macro stays small at every call site.
#include "core/check.h"

#include <cstdlib>
#include <cstring>

namespace kg::detail {

// The message is for the user; the source location only with KG_DEBUG_ERRORS set (non-empty, not "0"), as a
// bug report asks for it (docs/decisions.md, "Error messages").
void throw_error(const char* file, int line, const std::string& msg) {
  const char* debug = std::getenv("KG_DEBUG_ERRORS");
  if (debug == nullptr || *debug == '\0' || std::strcmp(debug, "0") == 0) throw Error(msg);
  const char* base = std::strstr(file, "kgpose/");
  std::string where = base ? base + 7 : file;
  throw Error(msg + " (at " + where + ":" + std::to_string(line) + ")");
}

}  // namespace kg::detail
