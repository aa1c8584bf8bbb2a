# §VI-A: min Σq² + pitch² + roll² of the flange s.t. the flange reaches x (carrying a tray flat).
name: kuka_tray
robot: kuka
