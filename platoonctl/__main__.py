from platoonctl.cli import script

script()
