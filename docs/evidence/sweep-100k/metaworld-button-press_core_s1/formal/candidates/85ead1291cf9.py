import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    hand_pos_to_first_obj_pos_y_temperature = 0.1621
    hand_pos_to_first_obj_pos_y_weight = 0.3964
    hand_pos_to_first_obj_pos_y = hand_pos_to_first_obj_pos_y_weight * np.exp(-np.abs(hand_pos[1] - first_obj_pos[1]) / hand_pos_to_first_obj_pos_y_temperature)
    first_obj_pos_to_target_pos_y_temperature = 0.0542
    first_obj_pos_to_target_pos_y_weight = 0.1035
    first_obj_pos_to_target_pos_y = first_obj_pos_to_target_pos_y_weight * np.exp(-np.abs(first_obj_pos[1] - target_pos[1]) / first_obj_pos_to_target_pos_y_temperature)
    total = hand_pos_to_first_obj_pos_y + first_obj_pos_to_target_pos_y
    return total, {"hand_pos_to_first_obj_pos_y": hand_pos_to_first_obj_pos_y, "first_obj_pos_to_target_pos_y": first_obj_pos_to_target_pos_y}
