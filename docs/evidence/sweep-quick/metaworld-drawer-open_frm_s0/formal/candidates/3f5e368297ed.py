import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    hand_pos_to_target_pos_temperature = 0.0728
    hand_pos_to_target_pos_weight = 0.0351
    hand_pos_to_target_pos = hand_pos_to_target_pos_weight * np.exp(-np.linalg.norm(hand_pos - target_pos) / hand_pos_to_target_pos_temperature)
    first_obj_pos_to_target_pos_temperature = 0.0469
    first_obj_pos_to_target_pos_weight = 0.1875
    first_obj_pos_to_target_pos = first_obj_pos_to_target_pos_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / first_obj_pos_to_target_pos_temperature)
    hand_pos_to_first_obj_pos_y_temperature = 0.1809
    hand_pos_to_first_obj_pos_y_weight = 0.2772
    hand_pos_to_first_obj_pos_y = hand_pos_to_first_obj_pos_y_weight * np.exp(-np.abs(hand_pos[1] - first_obj_pos[1]) / hand_pos_to_first_obj_pos_y_temperature)
    total = hand_pos_to_target_pos + first_obj_pos_to_target_pos + hand_pos_to_first_obj_pos_y
    return total, {"hand_pos_to_target_pos": hand_pos_to_target_pos, "first_obj_pos_to_target_pos": first_obj_pos_to_target_pos, "hand_pos_to_first_obj_pos_y": hand_pos_to_first_obj_pos_y}
