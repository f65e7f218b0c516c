// The 21 YCB-Video object classes: ids, names and the symmetric sets (reference/facts.md §1.5).
#pragma once

#include <array>
#include <string_view>

namespace kg::data {

inline constexpr int kNumYcbObjects = 21;
/// Network classes: background (0) + 21 objects.
inline constexpr int kNumYcbClasses = kNumYcbObjects + 1;

/// kYcbClassNames[id - 1] is the name of class id (1..21), in classes.txt order.
inline constexpr std::array<std::string_view, kNumYcbObjects> kYcbClassNames = {"002_master_chef_can",
                                                                                "003_cracker_box",
                                                                                "004_sugar_box",
                                                                                "005_tomato_soup_can",
                                                                                "006_mustard_bottle",
                                                                                "007_tuna_fish_can",
                                                                                "008_pudding_box",
                                                                                "009_gelatin_box",
                                                                                "010_potted_meat_can",
                                                                                "011_banana",
                                                                                "019_pitcher_base",
                                                                                "021_bleach_cleanser",
                                                                                "024_bowl",
                                                                                "025_mug",
                                                                                "035_power_drill",
                                                                                "036_wood_block",
                                                                                "037_scissors",
                                                                                "040_large_marker",
                                                                                "051_large_clamp",
                                                                                "052_extra_large_clamp",
                                                                                "061_foam_brick"};

/// Symmetric classes of the PoseCNN / DenseFusion / PVN3D / FFB6D protocol (ADD-S for these in ADD(S)).
inline constexpr std::array<int, 5> kYcbSymmetricIds = {13, 16, 19, 20, 21};
/// BOP's ycbv symmetric list (a different protocol; selectable in evaluation, never mixed silently).
inline constexpr std::array<int, 8> kBopYcbvSymmetricIds = {1, 13, 14, 16, 18, 19, 20, 21};

/// Name of class id 1..21; throws kg::Error naming the id otherwise (defined in ycb_classes.cpp).
std::string_view ycb_class_name(int id);
/// Id 1..21 of a class name, or -1 when the name is unknown.
int ycb_class_id(std::string_view name);
bool ycb_is_symmetric(int id);

}  // namespace kg::data
