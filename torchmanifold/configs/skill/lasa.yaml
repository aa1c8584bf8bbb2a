# A LASA handwriting shape (§VIII; 7 demonstrations, 2-D), learnt from its demonstrations as in
# the LfD experiments (Tables III-IV): 100 points per demonstration evenly spaced by arc length, a
# radius graph grown from 1e-6 × the extent with the temporal links, d = 1, K = 20. No robot, no
# oracle (the robot config is not used).
#   python train.py skill=lasa skill.shape=Snake
type: demonstrations
source: lasa
shape: Angle             # one of the 30 shapes (tm.skills.lasa.shapes())
name: lasa:${.shape}     # the tm.load_skill name
per_demo: 100            # points per demonstration (data.n is not used)
radius: 1.0e-6           # the graph's start radius, relative to the demonstrations' extent
model_defaults: {d: 1, num_kernels: 20}
