// Look-ups over the YCB class table.
#include "data/ycb_classes.h"

#include <algorithm>

#include "core/check.h"

namespace kg::data {

std::string_view ycb_class_name(int id) {
  KG_CHECK(id >= 1 && id <= kNumYcbObjects, "YCB class id ", id, " is out of range (expected 1..",
           kNumYcbObjects, ")");
  return kYcbClassNames[static_cast<size_t>(id - 1)];
}

int ycb_class_id(std::string_view name) {
  for (size_t i = 0; i < kYcbClassNames.size(); ++i)
    if (kYcbClassNames[i] == name) return static_cast<int>(i) + 1;
  return -1;
}

bool ycb_is_symmetric(int id) {
  return std::find(kYcbSymmetricIds.begin(), kYcbSymmetricIds.end(), id) != kYcbSymmetricIds.end();
}

}  // namespace kg::data
