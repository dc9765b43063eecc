"""Recording a Meshcat scene and exporting it as a standalone HTML file.

Meshcat keeps a recording as a ``MeshcatAnimation`` of the transforms and properties set while
recording. ``PublishRecording`` sends it to the viewer and ``StaticHtml`` serializes the whole
scene, the animation included, into one self-contained HTML page (the viewer inlined), which
plays offline in a browser.
"""

from pathlib import Path


def record_to_html(meshcat, run, path, frames_per_second=64.0):
    """Record what ``run()`` draws on ``meshcat`` and write the recording as standalone HTML.

    Parameters
    ----------
    meshcat : pydrake.geometry.Meshcat
    run : callable
        Draws the scene with time stamps, e.g. advances a Simulator of a Diagram that holds a
        ``MeshcatVisualizer`` of ``meshcat`` (the visualizer stamps its frames with the
        simulation time while ``meshcat`` records).
    path : str or Path
        The HTML file to write; missing parent directories are created.
    frames_per_second : float
        Frame rate of the recording.

    Returns
    -------
    Path
        ``path``.
    """
    meshcat.DeleteRecording()
    meshcat.StartRecording(frames_per_second=frames_per_second,
                           set_visualizations_while_recording=False)
    run()
    meshcat.StopRecording()
    meshcat.PublishRecording()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(meshcat.StaticHtml(), encoding="utf-8")
    return path
