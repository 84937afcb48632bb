"""The task-level client of the latent-policy graph (nav2_simple_commander's role): node
processes (``processes``), a graph of them with its client node (``graph``), the tasks over it
(``commander.Commander``) and the bag recorder node the record task runs (``recorder_node``)."""
