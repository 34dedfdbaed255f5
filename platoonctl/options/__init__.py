"""argparse option builders shared by several commands (one definition, one default, one help
text per option); the commands in platoonctl/commands/ call them."""
