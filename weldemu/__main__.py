from weldemu.cli import entry

entry()
