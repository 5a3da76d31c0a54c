import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    first_obj_pos_to_target_pos_temperature = 0.0200
    first_obj_pos_to_target_pos_weight = 0.4194
    first_obj_pos_to_target_pos = first_obj_pos_to_target_pos_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / first_obj_pos_to_target_pos_temperature)
    hand_pos_to_target_pos_temperature = 0.0276
    hand_pos_to_target_pos_weight = 0.0804
    hand_pos_to_target_pos = hand_pos_to_target_pos_weight * np.exp(-np.linalg.norm(hand_pos - target_pos) / hand_pos_to_target_pos_temperature)
    total = first_obj_pos_to_target_pos + hand_pos_to_target_pos
    return total, {"first_obj_pos_to_target_pos": first_obj_pos_to_target_pos, "hand_pos_to_target_pos": hand_pos_to_target_pos}
