<!-- rings: three glossy metal rings (rough gold, silver and copper tori) on a large metal
     floor whose roughness is a texture (polished and matte tiles), lit by a small area light
     and a dim sky. The floor is forty times the rings' size: a record rule tied to the scene's
     bounds merges the rings' records; the light the rings reflect onto the floor is small and
     bright; the floor's glossy lobe changes with the texture. Ours, CC0 (see SOURCE.md). -->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="resx" value="320"/>
    <default name="resy" value="180"/>

    <integrator type="path">
        <integer name="max_depth" value="10"/>
        <integer name="rr_depth" value="5"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="50"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <lookat origin="0.4, 3.4, 7.0" target="0.2, 0.3, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$resx"/>
            <integer name="height" value="$resy"/>
            <rfilter type="box"/>
            <string name="pixel_format" value="rgb"/>
        </film>
    </sensor>

    <bsdf type="roughconductor" id="floor">
        <string name="distribution" value="ggx"/>
        <string name="material" value="Cr"/>
        <texture type="bitmap" name="alpha">
            <string name="filename" value="textures/roughness.png"/>
            <boolean name="raw" value="true"/>
        </texture>
        <rgb name="specular_reflectance" value="0.5, 0.5, 0.5"/>
    </bsdf>
    <bsdf type="roughconductor" id="gold">
        <string name="distribution" value="ggx"/>
        <string name="material" value="Au"/>
        <float name="alpha" value="0.08"/>
    </bsdf>
    <bsdf type="roughconductor" id="silver">
        <string name="distribution" value="ggx"/>
        <string name="material" value="Ag"/>
        <float name="alpha" value="0.05"/>
    </bsdf>
    <bsdf type="roughconductor" id="copper">
        <string name="distribution" value="ggx"/>
        <string name="material" value="Cu"/>
        <float name="alpha" value="0.15"/>
    </bsdf>

    <!-- the floor: 40 x 40 at y = 0 -->
    <shape type="rectangle">
        <transform name="to_world"><rotate x="1" angle="-90"/><scale value="20"/></transform>
        <ref id="floor"/>
    </shape>

    <!-- gold: lying flat; silver: standing, turned towards the camera; copper: leaning -->
    <shape type="obj">
        <string name="filename" value="meshes/torus.obj"/>
        <transform name="to_world"><translate x="-2.2" y="0.23" z="0.2"/></transform>
        <ref id="gold"/>
    </shape>
    <shape type="obj">
        <string name="filename" value="meshes/torus.obj"/>
        <transform name="to_world">
            <rotate x="1" angle="90"/><rotate y="1" angle="-25"/><translate x="0.3" y="1.23" z="-0.6"/>
        </transform>
        <ref id="silver"/>
    </shape>
    <shape type="obj">
        <string name="filename" value="meshes/torus.obj"/>
        <transform name="to_world">
            <rotate z="1" angle="40"/><translate x="2.7" y="0.87" z="0.4"/>
        </transform>
        <ref id="copper"/>
    </shape>

    <!-- a small light above and behind the rings -->
    <shape type="rectangle">
        <transform name="to_world">
            <scale x="0.3" y="0.3"/>
            <lookat origin="1.0, 5.5, -3.0" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <emitter type="area">
            <rgb name="radiance" value="160, 150, 135"/>
        </emitter>
    </shape>

    <!-- dim sky -->
    <emitter type="constant">
        <rgb name="radiance" value="0.05, 0.06, 0.08"/>
    </emitter>
</scene>
