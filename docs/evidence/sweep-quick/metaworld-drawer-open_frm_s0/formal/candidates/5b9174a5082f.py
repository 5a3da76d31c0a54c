import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    hand_pos_to_target_pos_x_temperature = 0.0621
    hand_pos_to_target_pos_x_weight = 0.0258
    hand_pos_to_target_pos_x = hand_pos_to_target_pos_x_weight * np.exp(-np.abs(hand_pos[0] - target_pos[0]) / hand_pos_to_target_pos_x_temperature)
    first_obj_pos_to_target_pos_temperature = 0.0508
    first_obj_pos_to_target_pos_weight = 0.1410
    first_obj_pos_to_target_pos = first_obj_pos_to_target_pos_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / first_obj_pos_to_target_pos_temperature)
    hand_pos_to_first_obj_pos_y_temperature = 0.2178
    hand_pos_to_first_obj_pos_y_weight = 0.1857
    hand_pos_to_first_obj_pos_y = hand_pos_to_first_obj_pos_y_weight * np.exp(-np.abs(hand_pos[1] - first_obj_pos[1]) / hand_pos_to_first_obj_pos_y_temperature)
    hand_pos_to_target_pos_temperature = 0.4819
    hand_pos_to_target_pos_weight = 0.1473
    hand_pos_to_target_pos = hand_pos_to_target_pos_weight * np.exp(-np.linalg.norm(hand_pos - target_pos) / hand_pos_to_target_pos_temperature)
    total = hand_pos_to_target_pos_x + first_obj_pos_to_target_pos + hand_pos_to_first_obj_pos_y + hand_pos_to_target_pos
    return total, {"hand_pos_to_target_pos_x": hand_pos_to_target_pos_x, "first_obj_pos_to_target_pos": first_obj_pos_to_target_pos, "hand_pos_to_first_obj_pos_y": hand_pos_to_first_obj_pos_y, "hand_pos_to_target_pos": hand_pos_to_target_pos}
