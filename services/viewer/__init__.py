"""The live browser viewer (viser) of PRIOR training: services/viewer/app.py (ViewerApp),
cli.py (`prior viewer`, start_viewer / spawn_viewer for `prior up`)."""
