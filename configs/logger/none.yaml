# no experiment logger (logger=none); the checkpoint and the figure are still written
