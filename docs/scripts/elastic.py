import os
import sys; sys.path.insert(0, os.path.join(os.path.dirname(__file__), '..', '..'))
import numpy as np
from pdem.config import load_job
from pdem.run.simulation import Simulation
job=load_job(os.path.join(os.path.dirname(__file__), '..', '..', 'jobs', 'paper-compression-lubricated.toml'), overrides=sys.argv[1:]+['loading.max_strain=0.00012','loading.stop_fraction=0'])
sim=Simulation(job); m=sim.model
x0=m.blocks.position.copy()
sim.run()
s=sim.record.last
u=m.blocks.position-x0
c=x0; mid=(c[:,1]>0.05)&(c[:,1]<0.25)
ey=np.polyfit(c[mid,1],u[mid,1],1)[0]; ex=np.polyfit(c[mid,0],u[mid,0],1)[0]
print('failed',s['failed_springs'],'stress',s['stress']/1e6,'nominal strain',s['strain'],'E_nominal',s['stress']/s['strain']/1e9,'GPa')
print('interior strain', ey, ex, 'E_interior',s['stress']/(-ey)/1e9,'GPa nu', -ex/ey)
f=m.ifaces; bb=f.ib>=0
print('bond: mean kn*N per interface', np.mean(f.kn[bb]*4), 'median L',np.median(f.length[bb]),'median W',np.median(f.width[bb]))
con=job.contact; t=1.0
elen=np.median(f.width[bb])
print('contact stiffness for an edge of length W: dF/d(delta) = t a1 W / l0 =', t*con.a1*elen/con.reference_length)
