import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    first_obj_pos_to_target_pos_temperature = 0.4368
    first_obj_pos_to_target_pos_weight = 0.0117
    first_obj_pos_to_target_pos = first_obj_pos_to_target_pos_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / first_obj_pos_to_target_pos_temperature)
    hand_pos_to_first_obj_pos_temperature = 0.0365
    hand_pos_to_first_obj_pos_weight = 0.3578
    hand_pos_to_first_obj_pos = hand_pos_to_first_obj_pos_weight * np.exp(-np.linalg.norm(hand_pos - first_obj_pos) / hand_pos_to_first_obj_pos_temperature)
    hand_pos_to_target_pos_y_temperature = 0.0271
    hand_pos_to_target_pos_y_weight = 0.1303
    hand_pos_to_target_pos_y = hand_pos_to_target_pos_y_weight * np.exp(-np.abs(hand_pos[1] - target_pos[1]) / hand_pos_to_target_pos_y_temperature)
    action_effort_weight = 0.0434
    action_effort = -action_effort_weight * np.mean(np.square(action))
    total = first_obj_pos_to_target_pos + hand_pos_to_first_obj_pos + hand_pos_to_target_pos_y + action_effort
    return total, {"first_obj_pos_to_target_pos": first_obj_pos_to_target_pos, "hand_pos_to_first_obj_pos": hand_pos_to_first_obj_pos, "hand_pos_to_target_pos_y": hand_pos_to_target_pos_y, "action_effort": action_effort}
