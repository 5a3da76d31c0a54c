import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    first_obj_pos_to_target_pos_temperature = 0.0227
    first_obj_pos_to_target_pos_weight = 0.4307
    first_obj_pos_to_target_pos = first_obj_pos_to_target_pos_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / first_obj_pos_to_target_pos_temperature)
    hand_pos_to_target_pos_y_temperature = 0.0353
    hand_pos_to_target_pos_y_weight = 0.0692
    hand_pos_to_target_pos_y = hand_pos_to_target_pos_y_weight * np.exp(-np.abs(hand_pos[1] - target_pos[1]) / hand_pos_to_target_pos_y_temperature)
    total = first_obj_pos_to_target_pos + hand_pos_to_target_pos_y
    return total, {"first_obj_pos_to_target_pos": first_obj_pos_to_target_pos, "hand_pos_to_target_pos_y": hand_pos_to_target_pos_y}
