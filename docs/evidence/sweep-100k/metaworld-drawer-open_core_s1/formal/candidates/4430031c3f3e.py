import numpy as np


def reward_function(observation, action, target_pos):
    first_obj_pos = observation[4:7]
    hand_pos = observation[0:3]
    first_obj_pos_to_target_pos_temperature = 0.0713
    first_obj_pos_to_target_pos_weight = 0.0459
    first_obj_pos_to_target_pos = first_obj_pos_to_target_pos_weight * np.exp(-np.linalg.norm(first_obj_pos - target_pos) / first_obj_pos_to_target_pos_temperature)
    hand_pos_to_first_obj_pos_y_temperature = 0.1452
    hand_pos_to_first_obj_pos_y_weight = 0.0512
    hand_pos_to_first_obj_pos_y = hand_pos_to_first_obj_pos_y_weight * np.exp(-np.abs(hand_pos[1] - first_obj_pos[1]) / hand_pos_to_first_obj_pos_y_temperature)
    hand_pos_to_target_pos_x_temperature = 0.2847
    hand_pos_to_target_pos_x_weight = 0.0585
    hand_pos_to_target_pos_x = hand_pos_to_target_pos_x_weight * np.exp(-np.abs(hand_pos[0] - target_pos[0]) / hand_pos_to_target_pos_x_temperature)
    action_effort_weight = 0.0501
    action_effort = -action_effort_weight * np.mean(np.square(action))
    hand_pos_to_first_obj_pos_temperature = 0.0150
    hand_pos_to_first_obj_pos_weight = 0.1806
    hand_pos_to_first_obj_pos = hand_pos_to_first_obj_pos_weight * np.exp(-np.linalg.norm(hand_pos - first_obj_pos) / hand_pos_to_first_obj_pos_temperature)
    hand_pos_to_target_pos_temperature = 0.1002
    hand_pos_to_target_pos_weight = 0.1635
    hand_pos_to_target_pos = hand_pos_to_target_pos_weight * np.exp(-np.linalg.norm(hand_pos - target_pos) / hand_pos_to_target_pos_temperature)
    total = first_obj_pos_to_target_pos + hand_pos_to_first_obj_pos_y + hand_pos_to_target_pos_x + action_effort + hand_pos_to_first_obj_pos + hand_pos_to_target_pos
    return total, {"first_obj_pos_to_target_pos": first_obj_pos_to_target_pos, "hand_pos_to_first_obj_pos_y": hand_pos_to_first_obj_pos_y, "hand_pos_to_target_pos_x": hand_pos_to_target_pos_x, "action_effort": action_effort, "hand_pos_to_first_obj_pos": hand_pos_to_first_obj_pos, "hand_pos_to_target_pos": hand_pos_to_target_pos}
