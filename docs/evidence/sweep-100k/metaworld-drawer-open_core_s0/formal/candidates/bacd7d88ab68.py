import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    hand_pos_to_target_pos_y_temperature = 0.0253
    hand_pos_to_target_pos_y_weight = 0.0696
    hand_pos_to_target_pos_y = hand_pos_to_target_pos_y_weight * np.exp(-np.abs(hand_pos[1] - target_pos[1]) / hand_pos_to_target_pos_y_temperature)
    first_obj_pos_to_target_pos_temperature = 0.0364
    first_obj_pos_to_target_pos_weight = 0.4247
    first_obj_pos_to_target_pos = first_obj_pos_to_target_pos_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / first_obj_pos_to_target_pos_temperature)
    total = hand_pos_to_target_pos_y + first_obj_pos_to_target_pos
    return total, {"hand_pos_to_target_pos_y": hand_pos_to_target_pos_y, "first_obj_pos_to_target_pos": first_obj_pos_to_target_pos}
