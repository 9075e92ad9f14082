"""The live browser viewer (viser) of PRIOR training: app.py (ViewerApp, ViewerOptions) with its
scene, camera, select (env-selection handshake), panels and plots; streams.py (what it hears over
Zenoh); cli.py (`prior viewer`, start_viewer / spawn_viewer for `prior up`)."""
