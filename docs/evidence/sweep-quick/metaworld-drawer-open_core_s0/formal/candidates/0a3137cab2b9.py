import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    hand_pos_to_first_obj_pos_z_temperature = 0.0902
    hand_pos_to_first_obj_pos_z_weight = 0.3077
    hand_pos_to_first_obj_pos_z = hand_pos_to_first_obj_pos_z_weight * np.exp(-np.abs(hand_pos[2] - first_obj_pos[2]) / hand_pos_to_first_obj_pos_z_temperature)
    hand_pos_to_target_pos_temperature = 0.3359
    hand_pos_to_target_pos_weight = 0.0570
    hand_pos_to_target_pos = hand_pos_to_target_pos_weight * np.exp(-np.linalg.norm(hand_pos - target_pos) / hand_pos_to_target_pos_temperature)
    first_obj_pos_to_target_pos_temperature = 0.0440
    first_obj_pos_to_target_pos_weight = 0.1351
    first_obj_pos_to_target_pos = first_obj_pos_to_target_pos_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / first_obj_pos_to_target_pos_temperature)
    total = hand_pos_to_first_obj_pos_z + hand_pos_to_target_pos + first_obj_pos_to_target_pos
    return total, {"hand_pos_to_first_obj_pos_z": hand_pos_to_first_obj_pos_z, "hand_pos_to_target_pos": hand_pos_to_target_pos, "first_obj_pos_to_target_pos": first_obj_pos_to_target_pos}
