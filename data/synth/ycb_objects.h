// The 21 built-in YCB-Video objects as procedural textured meshes with roughly the real objects' dimensions.
// Not the real scanned models: shapes are composites of lathes, boxes, prisms and tubes (see the README
// section).
#pragma once

#include <vector>

#include <Eigen/Geometry>

#include "data/synth/mesh.h"

namespace kg::data::synth {

/// Procedural mesh of YCB class `class_id` (1..21, reference/facts.md §1.5), metres, centred at the centre of
/// its bounding box, "natural" resting side down along -z (cans and boxes upright, flat objects lying).
/// The texture atlas is atlas_size² texels. Deterministic (no RNG input).
/// The five symmetric classes {13, 16, 19, 20, 21} are symmetric in geometry AND texture under the transforms
/// of ycb_object_symmetries(), so their poses are truly ambiguous. The asymmetric classes whose bare shape
/// has a symmetry (the cans 1, 4, 6 under any turn about z; boxes 2, 3, 7, 8, 9 and the bottles 5, 12 under
/// 180° turns, the marker 18 under turns about its barrel) show their orientation in the texture: label
/// panels and logos over part of the circumference, seams, a different corner block on each box face, pull
/// rings on easy-open lids, all a few cm across so that they stay legible at 160×120. Throws kg::Error for an
/// id outside 1..21.
TexturedMesh make_ycb_object(int class_id, int atlas_size = 1024);

/// Non-identity object-frame transforms S with mesh(S x) == mesh(x) (geometry and texture) for the built-in
/// symmetric classes; empty for the others. Bowl: 180° about z (a 48-fold lathe, so any multiple of 7.5°);
/// wood block and foam brick: 180° about z and about x; clamps: 180° about x.
std::vector<Eigen::Affine3f> ycb_object_symmetries(int class_id);

}  // namespace kg::data::synth
