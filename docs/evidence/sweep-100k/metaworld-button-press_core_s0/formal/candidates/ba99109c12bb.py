import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    hand_pos_to_first_obj_pos_y_temperature = 0.0254
    hand_pos_to_first_obj_pos_y_weight = 0.2367
    hand_pos_to_first_obj_pos_y = hand_pos_to_first_obj_pos_y_weight * np.exp(-np.abs(hand_pos[1] - first_obj_pos[1]) / hand_pos_to_first_obj_pos_y_temperature)
    hand_pos_to_target_pos_temperature = 0.0905
    hand_pos_to_target_pos_weight = 0.2617
    hand_pos_to_target_pos = hand_pos_to_target_pos_weight * np.exp(-np.linalg.norm(hand_pos - target_pos) / hand_pos_to_target_pos_temperature)
    first_obj_pos_to_target_pos_z_temperature = 0.2523
    first_obj_pos_to_target_pos_z_weight = 0.0014
    first_obj_pos_to_target_pos_z = first_obj_pos_to_target_pos_z_weight * np.exp(-np.abs(first_obj_pos[2] - target_pos[2]) / first_obj_pos_to_target_pos_z_temperature)
    total = hand_pos_to_first_obj_pos_y + hand_pos_to_target_pos + first_obj_pos_to_target_pos_z
    return total, {"hand_pos_to_first_obj_pos_y": hand_pos_to_first_obj_pos_y, "hand_pos_to_target_pos": hand_pos_to_target_pos, "first_obj_pos_to_target_pos_z": first_obj_pos_to_target_pos_z}
