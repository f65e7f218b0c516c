// The rotational symmetries of the bare shapes (geometry only, texture ignored) of the 21 YCB classes'
// built-in procedural objects (data/synth/ycb_objects.cpp). The rotation error modulo them is
// eval/shape_symmetry.h's; kgpose_synth --format bop writes them into models_info.json.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace kg::data {

/// Object-frame rotations S under which a class's bare shape is unchanged, shape(S·x) = shape(x).
///
/// The axes are those of the built-in procedural objects (data/synth/ycb_objects.cpp: centred at the bounding
/// box, resting side down along −z), which are only approximately the real YCB objects: the real models'
/// frames are not guaranteed to put the same axes there, so on real YCB-Video the numbers are indicative
/// only.
///   cans 1, 4, 6 and the bowl 13      any turn about z (solids of revolution; the can's near top/bottom
///   flip,
///                                     1 mm of rim, is not counted)
///   marker 18                         any turn about x (its long axis; the cap's clip breaks it slightly)
///   boxes 2, 3, 7, 8, 9               180° about x, y and z (cuboids with three different sides; 9 is a
///                                     rounded-rectangle prism)
///   bottles 5, 12                     180° about z (elliptic cross-section, different top and bottom)
///   wood block 16                     the square prism's 8 turns: 90°/180°/270° about z, 180° about x, y and
///                                     the diagonals x ± y
///   foam brick 21                     its square is in the x–z plane: 90°/180°/270° about y, 180° about x, z
///                                     and the diagonals x ± z
///   clamps 19, 20                     180° about x
///   banana 10, pitcher 11, mug 14, drill 15, scissors 17: none
struct ShapeSymmetry {
  std::string description;              // e.g. "any turn about z"; "none"
  std::optional<Eigen::Vector3d> axis;  // a continuous symmetry: any turn about this unit object axis
  std::vector<Eigen::Matrix3d>
      turns;  // discrete non-identity symmetries (with `axis`: each maps it to ±itself)
};

/// The table above. Throws kg::Error for a class id outside 1..21.
const ShapeSymmetry& shape_symmetry(int class_id);

/// True unless the shape is unchanged by every turn about its z axis (cans, bowl): whether the yaw about the
/// table normal (eval/orientation.h) is a property of the object's shape.
bool shape_fixes_yaw(int class_id);

}  // namespace kg::data
