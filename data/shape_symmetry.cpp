// The bare-shape symmetry table of the built-in YCB objects.
#include "data/shape_symmetry.h"

#include <array>
#include <cmath>

#include <Eigen/Geometry>

#include "core/check.h"
#include "data/ycb_classes.h"

namespace kg::data {

namespace {

using Eigen::Matrix3d;
using Eigen::Vector3d;

Matrix3d turn(double deg, const Vector3d& axis) {
  return Eigen::AngleAxisd(deg * M_PI / 180.0, axis.normalized()).toRotationMatrix();
}

std::vector<Matrix3d> half_turns(const std::vector<Vector3d>& axes) {
  std::vector<Matrix3d> out;
  for (const Vector3d& a : axes) out.push_back(turn(180, a));
  return out;
}

// The 7 non-identity turns of a square prism whose square is perpendicular to `axis` (u, v: the square's
// sides): 90°, 180°, 270° about the axis and 180° about u, v and the diagonals u ± v.
std::vector<Matrix3d> square_prism(const Vector3d& axis, const Vector3d& u, const Vector3d& v) {
  std::vector<Matrix3d> out = half_turns({u, v, u + v, u - v});
  for (double deg : {90.0, 180.0, 270.0}) out.push_back(turn(deg, axis));
  return out;
}

ShapeSymmetry continuous(const Vector3d& axis, const std::string& what) { return {what, axis, {}}; }

std::array<ShapeSymmetry, kNumYcbObjects> build_table() {
  const Vector3d x = Vector3d::UnitX(), y = Vector3d::UnitY(), z = Vector3d::UnitZ();
  const ShapeSymmetry none{"none", std::nullopt, {}};
  const ShapeSymmetry cuboid{"180 deg about x, y, z", std::nullopt, half_turns({x, y, z})};
  const ShapeSymmetry bottle{"180 deg about z", std::nullopt, half_turns({z})};
  const ShapeSymmetry can = continuous(z, "any turn about z");
  const ShapeSymmetry clamp{"180 deg about x", std::nullopt, half_turns({x})};
  return {
      can,     // 1 master chef can
      cuboid,  // 2 cracker box
      cuboid,  // 3 sugar box
      can,     // 4 tomato soup can
      bottle,  // 5 mustard bottle
      can,     // 6 tuna fish can
      cuboid,  // 7 pudding box
      cuboid,  // 8 gelatin box
      cuboid,  // 9 potted meat can (rounded-rectangle prism)
      none,    // 10 banana
      none,    // 11 pitcher base
      bottle,  // 12 bleach cleanser
      can,     // 13 bowl
      none,    // 14 mug
      none,    // 15 power drill
      {"90 deg about z, 180 deg about x, y, x+y, x-y", std::nullopt, square_prism(z, x, y)},  // 16 wood block
      none,                                                                                   // 17 scissors
      continuous(x, "any turn about x"),  // 18 large marker
      clamp,                              // 19 large clamp
      clamp,                              // 20 extra large clamp
      {"90 deg about y, 180 deg about x, z, x+z, x-z", std::nullopt,
       square_prism(y, x, z)}};  // 21 foam brick
}

}  // namespace

const ShapeSymmetry& shape_symmetry(int class_id) {
  KG_CHECK(class_id >= 1 && class_id <= kNumYcbObjects, "shape_symmetry: class id ", class_id, " outside 1..",
           kNumYcbObjects);
  static const std::array<ShapeSymmetry, kNumYcbObjects> table = build_table();
  return table[static_cast<size_t>(class_id - 1)];
}

bool shape_fixes_yaw(int class_id) {
  const ShapeSymmetry& s = shape_symmetry(class_id);
  return !(s.axis && s.axis->isApprox(Vector3d::UnitZ()));
}

}  // namespace kg::data
