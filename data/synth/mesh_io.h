// TexturedMesh files: user meshes in (via data/object_models.h read_mesh, i.e. assimp), YCB-style model
// folders out (textured.obj + textured.mtl + texture_map.png, points.xyz), surface point sampling.
#pragma once

#include <filesystem>

#include "core/random.h"
#include "data/object_models.h"
#include "data/synth/mesh.h"

namespace kg::data::synth {

/// Loads any mesh assimp reads, multiplies positions by `scale` (e.g. 0.001 for millimetre files) and
/// computes area-weighted vertex normals. When the file has uvs and a readable diffuse texture, that texture
/// is used; otherwise the mesh gets spherical uvs and a procedural texture chosen by `texture_seed`. The
/// object frame is the file's own (not re-centred): poses refer to it. Throws kg::Error naming the file when
/// it is missing, unreadable, has no triangles, has non-finite vertices, or, after scaling, a diameter
/// outside [5 mm, 2 m] (the message suggests the --mesh-scale to use).
TexturedMesh load_user_mesh(const std::filesystem::path& path, double scale, uint32_t texture_seed);

/// Writes `dir/textured.obj` (v, vt, vn, f v/vt/vn; 7 significant digits), `dir/textured.mtl` (map_Kd
/// texture_map.png) and `dir/texture_map.png`, each atomically; creates dir.
void write_textured_obj(const std::filesystem::path& dir, const TexturedMesh& mesh);

/// Writes a BOP model: `ply` (ASCII PLY: per vertex x y z in millimetres, nx ny nz, texture_u texture_v; a
/// "comment TextureFile" naming the texture) and the texture PNG `texture` beside it, each atomically.
void write_bop_ply(const std::filesystem::path& ply, const std::filesystem::path& texture,
                   const TexturedMesh& mesh);

/// `n` points on the surface, area-weighted, deterministic for `gen`'s state (YCB's points.xyz has ~2600).
Points3 sample_surface_points(const TexturedMesh& mesh, int n, Generator& gen);

/// Distance from p to the nearest point of the mesh surface (brute force over triangles).
double distance_to_surface(const TexturedMesh& mesh, const Eigen::Vector3d& p);

}  // namespace kg::data::synth
