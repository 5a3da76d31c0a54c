import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    first_obj_pos_to_target_pos_y_temperature = 0.0342
    first_obj_pos_to_target_pos_y_weight = 0.0323
    first_obj_pos_to_target_pos_y = first_obj_pos_to_target_pos_y_weight * np.exp(-np.abs(first_obj_pos[1] - target_pos[1]) / first_obj_pos_to_target_pos_y_temperature)
    hand_pos_to_first_obj_pos_temperature = 0.0559
    hand_pos_to_first_obj_pos_weight = 0.4676
    hand_pos_to_first_obj_pos = hand_pos_to_first_obj_pos_weight * np.exp(-np.linalg.norm(hand_pos - first_obj_pos) / hand_pos_to_first_obj_pos_temperature)
    total = first_obj_pos_to_target_pos_y + hand_pos_to_first_obj_pos
    return total, {"first_obj_pos_to_target_pos_y": first_obj_pos_to_target_pos_y, "hand_pos_to_first_obj_pos": hand_pos_to_first_obj_pos}
